"""One suite over every registered mechanism and the MJCF example: what any mechanism gets by
being registered, checked alike for each.

For each mechanism:

* its declaration passes the checks on arrival (state table against the engine's
  statement and against its MJCF);
* a small validate run twice with the same seed writes byte-identical ``cases.csv`` and
  ``case_health.csv``, and a ``summary.json`` equal but for its timings;
* every study either runs on a small case, with the outcome the mechanism's declaration
  implies, or refuses in one line naming the argument, with exit 2;
* ``params --toml`` round-trips through ``--params``;
* the ``--json`` outputs carry their contract's keys (keys may be added, never renamed).

The runs are small (2 cases, 20 samples of the mechanism's own sample period) and shared
through module fixtures. The same-seed pair and the JSON keys it backs (10-36 s a mechanism
with a cold code cache) and the benchmark's throughput measurement (a process pool, a
baseline and a validate as a new process, about 13 s a mechanism) are in the slow tier, so
that the quick tier keeps its 5 minutes.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from harness.cli import MJCF_COMMANDS
from harness.cli import mechanism_of_file
from harness.mechanisms import get_mechanism, mechanism_names
from harness.mechanisms.checks import check_declaration
from helpers.cli import TESTS, run_cli

EXAMPLE = TESTS.parent / "mjcf" / "examples" / "crank_rocker.xml"
#: The mechanisms the project ships or an installed package registers (not those a test
#: module registers as it runs), and the example file.
NAMES = mechanism_names(joined=("builtin", "entry point")) + [EXAMPLE.name]


def _mechanism(name: str):
    if name == EXAMPLE.name:
        return mechanism_of_file({"mjcf": str(EXAMPLE)})
    return get_mechanism(name)


def _which(name: str) -> list[str]:
    return ["--mjcf", str(EXAMPLE)] if name == EXAMPLE.name else ["--mechanism", name]


def _small(mechanism) -> list[str]:
    """A sweep of 2 cases over 20 of the mechanism's own sample periods (the fewest that
    draw no warning)."""
    sample = mechanism.defaults.sample_period
    return ["--cases", "2", "--duration", repr(20 * sample), "--sample", repr(sample)]


def _period(mechanism) -> float:
    """The hold period of its runs: the controller's, or the sample period."""
    if mechanism.control is not None:
        return mechanism.control.control_period
    if mechanism.controller is not None:
        return mechanism.controller(mechanism.preset()).control_period
    return mechanism.defaults.sample_period


def _one_line_refusal(res, command: str) -> None:
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1, res.stderr
    assert lines[0].startswith(f"harness {command}: error: argument "), lines[0]


@pytest.fixture(scope="module", params=NAMES)
def name(request):
    return request.param


@pytest.fixture(scope="module")
def validated(name, tmp_path_factory):
    """The same small validate twice (the second with --json), and the mechanism."""
    mechanism = _mechanism(name)
    tmp = tmp_path_factory.mktemp(f"validate-{name}")
    argv = ["validate", *_which(name), *_small(mechanism), "--seed", "3", "--workers", "1"]
    first = run_cli(*argv, "--out", tmp / "a")
    second = run_cli(*argv, "--out", tmp / "b", "--json")
    return mechanism, tmp, first, second


def test_the_declaration_passes_its_checks(name):
    check_declaration(_mechanism(name))


@pytest.mark.slow      # the shared validate pair, 10-36 s a mechanism with a cold cache
def test_the_same_seed_writes_the_same_files(validated):
    """Every per-case computation is row-wise and bit-reproducible: two runs of the same
    sweep write the same bytes (summary.json but for its timings)."""
    _, tmp, first, second = validated
    # A deterministic run of 2 small cases: the exact models and MuJoCo at its accurate
    # settings agree on both (exit 0), on every mechanism here.
    assert first.returncode == 0 and second.returncode == 0, first.stderr + second.stderr
    for table in ("cases.csv", "case_health.csv"):
        assert (tmp / "a" / table).read_bytes() == (tmp / "b" / table).read_bytes(), table
    a, b = (json.loads((tmp / run / "summary.json").read_text()) for run in "ab")
    for doc in (a, b):
        doc.pop("timings_s")
        doc.pop("timing")
    assert a == b


#: summary.json's keys (validate --json prints it without its timings): every mechanism's,
#: and those of a controlled one, an imported file's.
SUMMARY_KEYS = {"cases_finished", "chunk_retries", "condition_3", "configuration", "exit_code",
                "failures", "interrupted", "kept_cases", "max_constraint_residual",
                "mechanism", "observed_order", "outcomes", "pairs", "parameters",
                "perturbation", "plant", "reduced_integrators", "reduced_step_choice",
                "region_bounds", "region_coordinates", "region_half_widths", "typical_case",
                "verdict_rule", "versions", "warnings"}
CONTROLLED_KEYS = {"K", "equilibrium", "setpoint"}
IMPORTED_KEYS = {"file_settings", "imported"}
PAIR_KEYS = {"verdicts", "cases", "failed_only"}
VARIABLE_KEYS = {"max_raw", "case_max_raw", "median_raw", "max_extrapolated",
                 "max_numerical_error_a", "max_numerical_error_b"}


@pytest.mark.slow      # shares the validate pair above
def test_validate_json_carries_its_keys(validated):
    mechanism, _, _, second = validated
    doc = json.loads(second.stdout)
    want = set(SUMMARY_KEYS)
    if mechanism.control is not None:
        want |= CONTROLLED_KEYS
    if mechanism.hints.source:
        want |= IMPORTED_KEYS
    assert want <= set(doc), sorted(want - set(doc))
    assert not {"timings_s", "timing"} & set(doc)
    for key, pair in doc["pairs"].items():
        assert PAIR_KEYS <= set(pair), key
        for var in mechanism.defaults.compared:
            assert VARIABLE_KEYS <= set(pair[var]), (key, var)
    assert doc["cases_finished"] == 2 and doc["exit_code"] == 0


def test_params_toml_round_trips(name, tmp_path):
    """The TOML `params --toml` prints reads back as the same parameter set, which prints
    as the same assignments."""
    printed = run_cli("params", *_which(name), "--toml")
    assert printed.returncode == 0, printed.stderr
    path = tmp_path / "params.toml"
    path.write_text(printed.stdout)
    again = run_cli("params", *_which(name), "--params", path, "--toml")
    assert again.returncode == 0, again.stderr

    def assignments(text):
        return [ln for ln in text.splitlines() if "=" in ln and not ln.startswith(("#", "preset"))]
    assert assignments(again.stdout) == assignments(printed.stdout)
    mechanism = _mechanism(name)
    from harness.parameters import load
    assert load(mechanism, path) == mechanism.preset()


# ----------------------------------------------------------------------------- studies
def _parameter(mechanism) -> str:
    """A parameter to study (an imported file has none of its own: any name, refused)."""
    return mechanism.parameter_names[0] if mechanism.parameter_names else "m"


def _study_argv(study: str, mechanism, name: str, tmp) -> list[str]:
    which = _which(name)
    small = _small(mechanism)
    duration = 20 * mechanism.defaults.sample_period
    if study == "simulate":
        return ["simulate", *which, "--duration", repr(duration), "--json"]
    if study == "power":
        return ["power", *which, *small, "--workers", "1", "--parameters",
                _parameter(mechanism), "--out", tmp / "power", "--json"]
    if study == "roa":
        return ["roa", *which, "--rays", "4", "--tolerance", "0.5", "--horizon",
                repr(50 * _period(mechanism)), "--workers", "1", "--out", tmp / "roa", "--json"]
    if study in ("sensors", "design", "audit"):
        return [study, *which, "--json"]
    if study == "precision":
        return ["bench", *which, "--precision", "--cases", "1", "--duration",
                repr(duration), "--figure", tmp / "wp.png", "--json"]
    raise AssertionError(study)


def _expected(study: str, mechanism, name: str) -> int:
    """What the declaration implies: 0 where the study applies, 2 where it refuses."""
    command = "bench" if study == "precision" else study
    if name == EXAMPLE.name and command not in MJCF_COMMANDS:
        return 2
    if study in ("roa", "sensors", "design"):
        return 0 if mechanism.control is not None else 2
    if study == "audit":
        return 0 if mechanism.model.audit is not None else 2
    return 0


#: The keys of each study's --json output (a contract).
STUDY_KEYS = {
    "simulate": {"mechanism", "model", "step", "params", "t", "residual", "failure", "warnings",
                 "exit_code", "versions"},
    "design": {"mechanism", "equilibrium", "setpoint", "state_order", "A", "B", "b_star",
               "b_star_matrix", "P", "Q", "controllable", "rank", "K", "eigenvalues", "inputs",
               "dimensions"},
    "sensors": {"equilibrium", "subsystem", "method", "eigenvalues", "subsets", "minimal",
                "minimal_detectable"},
    "roa": {"plane", "rays", "models", "disagreement", "horizon", "scales", "tolerance",
            "interrupted"},
    "audit": {"rows"},
    "precision": {"mechanism", "cases", "duration", "figure", "rows", "cost_unit", "reference"},
}


@pytest.mark.parametrize("study", ["simulate", "power", "roa", "sensors", "design", "audit",
                                   "precision"])
def test_every_study_runs_or_refuses_in_one_line(name, study, tmp_path):
    mechanism = _mechanism(name)
    res = run_cli(*_study_argv(study, mechanism, name, tmp_path))
    want = _expected(study, mechanism, name)
    command = "bench" if study == "precision" else study
    if want == 2:
        _one_line_refusal(res, command)
        return
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    if study == "power":
        # The power table of the one parameter studied, both signs.
        assert set(doc) == {_parameter(mechanism)}, doc
        assert {"+", "-", "ladder"} <= set(doc[_parameter(mechanism)])
    else:
        assert STUDY_KEYS[study] <= set(doc), sorted(STUDY_KEYS[study] - set(doc))
    if study == "simulate":
        assert set(mechanism.state_names) <= set(doc) and len(doc["t"]) > 1
        assert doc["failure"] == "" and np.all(np.isfinite(doc[mechanism.state_names[0]]))


def test_fit_recovers_a_parameter_from_the_models_own_record(name, tmp_path):
    """`simulate --csv` of the reduced model, sampled at its hold period (so the replayed
    inputs are the ones that drove it), fitted from the true value with a stated noise:
    the fit stays at the truth and converges at once, since the record is the model's own
    to round-off; an imported file refuses in one line (fit takes no --mjcf)."""
    mechanism = _mechanism(name)
    period = _period(mechanism)
    step = mechanism.default_plant.reduced_step / 2
    record = tmp_path / "record.csv"
    sim = run_cli("simulate", *_which(name), "--duration", repr(20 * period), "--sample",
                  repr(period), "--step", repr(step), "--csv", record)
    assert sim.returncode == 0, sim.stderr
    measured = [c for c in record.read_text().splitlines()[0].split(",")
                if c in mechanism.state_names]
    parameter = _parameter(mechanism)
    res = run_cli("fit", *_which(name), "--data", record, "--parameters", parameter, "--step",
                  repr(step), "--noise", ",".join(f"{c}=1e-6" for c in measured), "--out",
                  tmp_path / "fit", "--json")
    if "fit" not in MJCF_COMMANDS and name == EXAMPLE.name:
        _one_line_refusal(res, "fit")
        return
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    estimate = doc["estimates"][parameter]
    true = getattr(mechanism.preset(), parameter)
    # The record is the model's own at the same step: the residual is round-off, so the
    # estimate moves from the truth by far less than its standard error (1e-6 noise).
    assert doc["converged"] and abs(estimate["value"] - true) <= 1e-3 * estimate["std"]


@pytest.mark.slow
def test_bench_measures_every_mechanism(name):
    """`harness bench` (throughput, a process pool, the plain baseline, a validate as a
    new process) on a small sweep; an imported file refuses in one line."""
    mechanism = _mechanism(name)
    sample = mechanism.defaults.sample_period
    res = run_cli("bench", *_which(name), "--cases", "2", "--duration", repr(20 * sample),
                  "--no-scaling", "--baseline-cases", "1", "--json")
    if name == EXAMPLE.name:
        _one_line_refusal(res, "bench")
        return
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    for key in ("mujoco_step_cost_us", "machine_limit_steps_per_s", "sweep",
                "mujoco_steps_per_s_in_sweep", "reduced_case_seconds_per_s",
                "reduced_over_mujoco_wall", "baseline", "validate_end_to_end",
                "speedup_over_baseline_per_case", "fixed_costs_s"):
        assert key in doc, key
    assert doc["mujoco_step_cost_us"] > 0 and doc["validate_end_to_end"]["wall_s"] > 0
