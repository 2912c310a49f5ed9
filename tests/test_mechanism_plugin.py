"""A third mechanism declared outside the harness gets `simulate` and `validate` with no
edit under harness/: the planar pendulum in Cartesian coordinates of
:mod:`fixtures.pendulum_plugin` (open loop, and held by an LQR of its own), against the
minimal model in its angle (:mod:`references.pendulum`).

The fixture registers the mechanisms when imported; the CLI imports it with
``--plugin fixtures.pendulum_plugin`` (tests/ is on the path: pytest's ``pythonpath``).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from fixtures.pendulum_plugin import (CONTROL_PERIOD, FORCED, PENDULUM, PHI_STAR,
                                      PendulumParameters, design)
from harness.forms import columns_of, numeric_model
from harness.mechanisms import get_mechanism
from helpers.cli import run_cli
from references.pendulum import minimal, minimal_closed_loop

PLUGIN = "fixtures.pendulum_plugin"


def _harness(*args, cwd):
    return run_cli(*args, "--plugin", PLUGIN, cwd=cwd)


def test_registered_and_listed(tmp_path):
    assert get_mechanism("pendulum") is PENDULUM
    res = _harness("mechanisms", "--json", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    names = [m["name"] for m in json.loads(res.stdout)["mechanisms"]]
    assert names[:2] == ["ballbeam", "andrews"] and "pendulum" in names


def test_simulate_every_model_against_the_minimal_pendulum(tmp_path):
    """RK4 at 1 ms on both forms: error O(h^4) ~1e-10 m over 1 s against the minimal
    model; MuJoCo (RK4, tendon equality with solref = 2 dt, order 2): ~1e-5 m."""
    runs = {}
    for model in ("redundant", "multipliers", "mujoco"):
        res = _harness("simulate", "--mechanism", "pendulum", "--model", model, "--json",
                       cwd=tmp_path)
        assert res.returncode == 0, res.stderr
        runs[model] = json.loads(res.stdout)
    t = np.array(runs["redundant"]["t"])
    x, y = minimal(0.6, t)
    for model, tol in (("redundant", 1e-9), ("multipliers", 1e-9), ("mujoco", 1e-4)):
        err = max(np.abs(np.array(runs[model]["px"]) - x).max(),
                  np.abs(np.array(runs[model]["py"]) - y).max())
        print(model, err)
        assert err < tol, (model, err)


def test_validate_runs_with_no_harness_edit(tmp_path):
    res = _harness("validate", "--mechanism", "pendulum", "--cases", "8", "--levels", "3",
                   "--out", str(tmp_path / "run"), "--json", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["mechanism"] == "pendulum"
    assert summary["pairs"]["mujoco~redundant"]["verdicts"] == {"consistent": 8}
    # Three levels: MuJoCo's own observed order, nominal 2 (soft rod, solref = 2 dt).
    assert abs(summary["observed_order"]["median"] - 2.0) < 0.3
    assert (tmp_path / "run" / "report.md").read_text().startswith(
        "# Validation run: planar pendulum")
    # 100 samples over the default 1 s: nothing to warn of. Over 0.05 s, 5 samples are
    # too few for pointwise error estimates: said on stderr and in summary.json.
    assert summary["warnings"] == [] and "warning" not in res.stderr
    res = _harness("validate", "--mechanism", "pendulum", "--cases", "2", "--duration", "0.05",
                   "--no-logs", "--out", str(tmp_path / "short"), "--json", cwd=tmp_path)
    # A warning, not a verdict: over 0.05 s the models agree as over 1 s (exit 0).
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["pairs"]["mujoco~redundant"]["verdicts"] == {"consistent": 2}
    (warning,) = json.loads(res.stdout)["warnings"]
    assert warning.startswith("only 5 samples") and "only 5 samples" in res.stderr


@pytest.mark.slow      # the same scheduler path as test_distributed's quick cases, on a plugin, ~9 s
def test_validate_results_do_not_depend_on_workers_or_chunking(tmp_path):
    """The generic pipeline on a process pool in chunks of 3 cases (the last one 2)
    gives the same cases.csv, byte for byte, and the same summary (less timing) as one
    batch in this process: every per-case computation is row-wise."""
    runs = {}
    for label, extra in (("inline", ()), ("pool", ("--workers", "2", "--chunk-size", "3"))):
        out = tmp_path / label
        res = _harness("validate", "--mechanism", "pendulum", "--cases", "8", "--no-logs",
                       "--out", str(out), *extra, cwd=tmp_path)
        assert res.returncode == 0, res.stderr
        summary = json.loads((out / "summary.json").read_text())
        summary.pop("timings_s")
        summary.pop("timing")
        runs[label] = ((out / "cases.csv").read_bytes(), summary)
    assert runs["pool"][0] == runs["inline"][0]
    assert runs["pool"][1] == runs["inline"][1]
    res = _harness("validate", "--mechanism", "pendulum", "--workers", "-1",
                   "--out", str(tmp_path / "bad"), cwd=tmp_path)
    assert res.returncode == 2 and "--workers" in res.stderr and not (tmp_path / "bad").exists()


def test_closed_loop_simulate_against_the_minimal_model(tmp_path):
    """The controller hook on every model. From 0.3 rad (0.1 rad off the set point) the
    law brings the bob to phi* = 0.4 rad. The redundant and multiplier forms (RK4 at
    1 ms, two steps per held period) follow the minimal closed loop with the same
    held law to 1e-9 m at every sample (observed 1.4e-13 m: RK4's h^4 error on a
    4.7 rad/s pendulum is ~1e-11 per second, and the law sees the same state at the
    same instants; the law applied one period late is off by 3e-4 m). MuJoCo
    (soft rod, solref 2 dt, order 2) to 1e-6 m (observed 4e-8 m; the decaying
    closed loop keeps it below the open-loop test's 1e-5)."""
    law = design(PendulumParameters())
    ref = minimal_closed_loop(law, 0.3, 0.0, 1.0)
    px_ref = PendulumParameters().l * np.sin(ref[::5, 0])          # every 10 ms sample
    assert abs(ref[-1, 0] - PHI_STAR) < 1e-3 and abs(ref[0, 0] - PHI_STAR) > 0.09
    x0 = PendulumParameters().l * math.sin(0.3)
    for model, tol in (("redundant", 1e-9), ("multipliers", 1e-9), ("mujoco", 1e-6)):
        res = _harness("simulate", "--mechanism", "pendulum_lqr", "--model", model,
                       "--ic", f"px={x0!r}", "--json", cwd=tmp_path)
        assert res.returncode == 0, res.stderr
        px = np.array(json.loads(res.stdout)["px"])
        assert px.shape == px_ref.shape
        err = np.abs(px - px_ref).max()
        print(model, err)
        assert err < tol, (model, err)
    # A step that does not divide the control period is refused, naming the flag.
    res = _harness("simulate", "--mechanism", "pendulum_lqr", "--step", "2.5e-3", cwd=tmp_path)
    assert res.returncode == 2 and "--step" in res.stderr and "control period" in res.stderr


def test_closed_loop_validate_and_the_failure_hook(tmp_path):
    """validate under the law: MuJoCo and both forms consistent on all 8 cases, the
    summary naming the control period. Then a bob started fast toward the horizontal
    (next to a quiet one): the mechanism's failure check marks it `fell` on every model,
    within one control period of each other, and leaves the other case alone."""
    res = _harness("validate", "--mechanism", "pendulum_lqr", "--cases", "8", "--no-logs",
                   "--out", str(tmp_path / "run"), "--json", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["configuration"]["control_period"] == CONTROL_PERIOD
    assert summary["pairs"]["mujoco~redundant"]["verdicts"] == {"consistent": 8}
    assert summary["pairs"]["redundant~multipliers"]["verdicts"] == {"consistent": 8}
    assert summary["failures"] == {"mujoco": 0, "redundant": 0, "multipliers": 0}
    assert "control period 0.002 s" in (tmp_path / "run" / "report.md").read_text()

    from harness import control
    from harness import runs as mr
    from harness.plant import MujocoSetup, simulate_mujoco
    params = PendulumParameters()
    law = control.own_law(FORCED, params)
    # Started at 1.45 rad moving outward fast, the bob passes 85 degrees before the law
    # turns it back: every model must call it `fell`.
    px0, v0 = params.l * math.sin(1.45), 1.5
    z0 = mr.assemble(FORCED, params, [[px0], [0.1]], [[v0], [0.0]])
    runs = [mr.simulate_reduced(FORCED, form, params, z0, duration=0.2, sample_period=1e-2,
                                step=1e-3, law=law) for form in ("redundant", "multipliers")]
    limit = params.l * math.cos(math.radians(5))
    for tr in runs:
        # A reduced run is checked after every control period and frozen at its last
        # healthy state: still short of the limit.
        assert abs(tr.z[0, -1, 0]) <= limit
    start = columns_of(numeric_model(FORCED), z0[:, None, :],
                       FORCED.model.parameter_vector(params), False)[:, 0]
    runs.append(simulate_mujoco(FORCED, params, start, duration=0.2, sample_period=1e-2,
                                setup=MujocoSetup(1e-3, "rk4"), law=law))
    for tr in runs:
        assert list(tr.failure) == ["fell", ""], (tr.model, tr.failure)
        assert tr.failed_at[0] < 0.2 and np.isnan(tr.failed_at[1])
    # Every model is checked after every control period: they notice within one.
    times = [tr.failed_at[0] for tr in runs]
    assert max(times) - min(times) <= CONTROL_PERIOD * (1 + 1e-9)


def test_bad_input_on_a_plugin_mechanism_is_one_line_and_exit_2(tmp_path):
    """What a user mistypes on a plugin mechanism: one line naming the argument, exit 2,
    no run directory left behind."""
    (tmp_path / "bad.toml").write_text('l = "abc"\n')
    (tmp_path / "neg.toml").write_text("m = -1\n")
    quick = ("--cases", "2", "--duration", "0.02", "--no-logs")
    for args, flag in (
            (("validate", "--mechanism", "pendulum_lqr", *quick, "--seed", "-1"), "--seed"),
            (("validate", "--mechanism", "pendulum_lqr", *quick, "--scheduler", "foo"),
             "--scheduler"),
            (("validate", "--mechanism", "pendulum_lqr", *quick, "--dt", "3e-3"), "--dt"),
            # 2e6 samples per case: more than a chunk's trajectories may hold.
            (("validate", "--mechanism", "pendulum_lqr", "--cases", "4", "--duration",
              "4000", "--sample", "2e-3", "--no-logs"), "--duration"),
            (("simulate", "--mechanism", "pendulum_lqr", "--params", "bad.toml"), "--params"),
            (("simulate", "--mechanism", "pendulum_lqr", "--params", "neg.toml", "--model",
              "mujoco"), "--params"),
            (("simulate", "--mechanism", "pendulum_lqr", "--ic", "px=0.1", "--ic", "px=0.2"),
             "--ic")):
        res = _harness(*args, "--out", str(tmp_path / "run"), cwd=tmp_path) \
            if args[0] == "validate" else _harness(*args, cwd=tmp_path)
        lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
        assert res.returncode == 2 and len(lines) == 1 and flag in lines[0], (args, res.stderr)
        assert not (tmp_path / "run").exists()
    # Repeated --ic options merge.
    res = _harness("simulate", "--mechanism", "pendulum_lqr", "--ic", "px=0.1", "--ic",
                   "px_dot=0.2", "--json", cwd=tmp_path)
    out = json.loads(res.stdout)
    assert (out["px"][0], out["px_dot"][0]) == (0.1, 0.2)
