"""A declaration found and checked: an installed package's entry point
registers a mechanism; a state table that does not match the engine or the MJCF is
refused in one line; condition (3) and the constraint drift are watched on every
mechanism; `harness --version` and a bare `harness` answer."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
from pathlib import Path

import numpy as np
import pytest

from fixtures import pendulum_plugin as plugin
from harness.mechanisms import MechanismError, Role, StateVariable, get_mechanism
from harness.mechanisms.checks import check_declaration
from harness.pipeline.config import SweepConfig
from harness.studies.validate import run_validation
from helpers.cli import run_cli, run_process
from references.pendulum import minimal


def _with(mechanism, name: str, **records):
    """`mechanism` renamed, with fields of its records changed (``model={...}``)."""
    return dataclasses.replace(mechanism, name=name, **{
        record: dataclasses.replace(getattr(mechanism, record), **fields)
        for record, fields in records.items()})


# ----------------------------------------------------------------------------- entry points
def _installed_plugin(tmp_path: Path) -> dict:
    """A package installed the way pip leaves it: its module (a mechanism built on the
    fixture plugin's pendulum) and a .dist-info with an entry point in the group
    harness.mechanisms, on PYTHONPATH (beside the tests' directory, which
    :func:`helpers.cli.run_process` adds)."""
    site = tmp_path / "site"
    (site / "fourbar_plugin-0.1.dist-info").mkdir(parents=True)
    (site / "fourbar_plugin-0.1.dist-info" / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: fourbar-plugin\nVersion: 0.1\n")
    (site / "fourbar_plugin-0.1.dist-info" / "entry_points.txt").write_text(
        "[harness.mechanisms]\npendulum_ep = fourbar_plugin:mechanism\n")
    (site / "fourbar_plugin.py").write_text(
        "import dataclasses\n"
        "def mechanism():\n"
        "    from fixtures.pendulum_plugin import PENDULUM\n"
        "    return dataclasses.replace(PENDULUM, name='pendulum_ep')\n")
    path = os.pathsep.join(filter(None, [str(site), os.environ.get("PYTHONPATH", "")]))
    return dict(os.environ, PYTHONPATH=path)


def test_an_installed_entry_point_registers_a_mechanism(tmp_path):
    """No --plugin: installing the package is registering it."""
    env = _installed_plugin(tmp_path)
    listed = run_process("mechanisms", "--json", env=env, cwd=tmp_path, timeout=300)
    assert listed.returncode == 0, listed.stderr
    names = [m["name"] for m in json.loads(listed.stdout)["mechanisms"]]
    assert "pendulum_ep" in names and {"ballbeam", "andrews"} <= set(names)
    run = run_process("simulate", "--mechanism", "pendulum_ep", "--duration", "0.1", "--json",
                      env=env, cwd=tmp_path, timeout=300)
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout)
    # Released from rest at 0.6 rad: the bob's first 0.1 s, px against the minimal model
    # (RK4 at 1 ms: O(h^4) ~1e-11 m over 0.1 s).
    t = np.asarray(out["t"])
    px_ref, _ = minimal(0.6, t)
    np.testing.assert_allclose(out["px"], px_ref, atol=1e-9)


def test_an_unknown_mechanism_names_the_ways_to_register_one():
    res = run_cli("validate", "--mechanism", "fourbar")
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    for way in ("--mechanism", "entry point", "harness.mechanisms", "--plugin", "--mjcf"):
        assert way in res.stderr, (way, res.stderr)


# ----------------------------------------------------------------------------- checks
def _swapped_rates():
    """A likely mistake: the table's order is not the engine's."""
    m = plugin.PENDULUM
    return _with(m, "bad_order", model=dict(coordinates=m.coordinates[::-1],
                                             rates=m.rates[::-1]))


@pytest.mark.parametrize("change,needle", [
    (_swapped_rates, "engine's, in order, are (px, py)"),
    (lambda: _with(
        plugin.PENDULUM, "bad_joint", model=dict(
            coordinates=(StateVariable("px", "m", Role.COORDINATE, "qx", True),
                         plugin.PENDULUM.coordinates[1]),
            rates=(StateVariable("px_dot", "m/s", Role.RATE, "qx", True),
                   plugin.PENDULUM.rates[1]))), "no joint 'qx'"),
    (lambda: _with(
        plugin.PENDULUM, "bad_unit", model=dict(
            coordinates=(StateVariable("px", "rad", Role.COORDINATE, "px", True),
                         plugin.PENDULUM.coordinates[1]))), "a hinge expected"),
    (lambda: _with(plugin.PENDULUM, "bad_compare", defaults=dict(compared={"qq": 1e-9})),
     "compared variable 'qq'"),
    (lambda: _with(plugin.FORCED, "bad_actuator", plant=dict(actuators=("pull",))),
     "input actuator 'pull'"),
    (lambda: _with(plugin.PENDULUM, "bad_equality",
                   plant=dict(build_model=lambda params, dt, integrator="RK4":
                              _without_equality(params, dt))),
     "no active equality"),
])
def test_a_mismatched_declaration_is_refused_in_one_line(change, needle):
    with pytest.raises(MechanismError) as info:
        check_declaration(change())
    message = str(info.value)
    assert "\n" not in message and needle in message, message


def _without_equality(params, dt):
    import mujoco
    xml = plugin.mjcf_text(params, dt)
    start, end = xml.index("<equality>"), xml.index("</equality>") + len("</equality>")
    return mujoco.MjSpec.from_string(xml[:start] + xml[end:]).compile()


def test_a_refused_plugin_is_one_line_on_the_command_line(tmp_path, monkeypatch):
    (tmp_path / "bad_plugin.py").write_text(
        "import dataclasses\n"
        "from harness.mechanisms import register\n"
        "from fixtures.pendulum_plugin import PENDULUM\n"
        "register(dataclasses.replace(PENDULUM, name='bad_order', model=dataclasses.replace(\n"
        "    PENDULUM.model, coordinates=PENDULUM.coordinates[::-1],\n"
        "    rates=PENDULUM.rates[::-1])))\n")
    monkeypatch.syspath_prepend(tmp_path)          # the user's module, not the tests'
    try:
        res = run_cli("validate", "--plugin", "bad_plugin", "--mechanism", "bad_order")
    finally:
        sys.modules.pop("bad_plugin", None)
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert "--plugin" in res.stderr and "engine's, in order" in res.stderr


def test_a_plugins_deprecations_and_errors_reach_the_command_line(tmp_path, monkeypatch):
    """Python hides a DeprecationWarning raised outside __main__; the CLI prints those of
    the declarations it loads (here a plugin reading a flat field) as one warning line,
    and a plugin raising any error at import is one line naming --plugin, exit 2."""
    (tmp_path / "old_plugin.py").write_text(
        "from fixtures.pendulum_plugin import PENDULUM\n"
        "COMPARED = PENDULUM.compared\n")
    (tmp_path / "broken_plugin.py").write_text("raise RuntimeError('no such\\nfile')\n")
    monkeypatch.syspath_prepend(tmp_path)
    try:
        old = run_cli("mechanisms", "--plugin", "old_plugin")
        broken = run_cli("mechanisms", "--plugin", "broken_plugin")
    finally:
        sys.modules.pop("old_plugin", None)
        sys.modules.pop("broken_plugin", None)
    assert old.returncode == 0, old.stderr
    assert old.stderr == ("harness: warning: Mechanism.compared is deprecated: read "
                          "Mechanism.defaults.compared (SweepDefaults)\n"), old.stderr
    assert broken.returncode == 2 and broken.stderr.count("\n") == 1, broken.stderr
    assert "argument --plugin: 'broken_plugin': RuntimeError: no such file" in broken.stderr


# ----------------------------------------------------------------------------- the flat record
def test_a_flat_declaration_still_builds_warns_and_validates():
    """The one test of the deprecated path: the pendulum declared as earlier releases'
    single record (flat fields, one MuJoCo setup from dt/reduced_step, a `rebuild`
    recipe) builds into the same records as the fixture's, with one DeprecationWarning
    naming the record each field now belongs to; it pickles by its recipe; reading a flat
    field (a record's, or the setup's dt) warns naming its new home; and the
    mechanism validates (2 cases of the fixture's default region, 0.2 s: MuJoCo and
    both forms consistent, as the fixture's own pendulum is)."""
    from harness.mechanisms import Mechanism, get_mechanism
    new = plugin.PENDULUM
    flat = dict(
        parameters=new.model.parameters, presets=new.model.presets,
        default_preset=new.model.default_preset, provenance=new.model.provenance,
        system=new.model.system, parameter_vector=new.model.parameter_vector,
        coordinates=new.coordinates, rates=new.rates, nominal=new.model.nominal,
        build_model=new.plant.build_model, region=new.defaults.region,
        compared=new.defaults.compared, duration=new.defaults.duration,
        sample_period=new.defaults.sample_period, notes=new.hints.notes,
        dt=1e-3, reduced_step=1e-3, rebuild=(get_mechanism, ("pendulum",)))
    with pytest.warns(DeprecationWarning) as caught:
        old = Mechanism("pendulum_flat", new.title, **flat)
    (warning,) = [w for w in caught if issubclass(w.category, DeprecationWarning)]
    message = str(warning.message)
    assert "Mechanism('pendulum_flat', ...) with flat fields is deprecated" in message
    for record in ("ModelSpec(parameters=", "PlantSpec(build_model=", "SweepDefaults(region=",
                   "OutputHints(notes=", "PlantSpec(setups=(PlantSetup(...),)) for dt",
                   "travels_by(mechanism, fn, args) for rebuild"):
        assert record in message, (record, message)
    assert (old.model, old.defaults, old.hints) == (new.model, new.defaults, new.hints)
    assert old.plant.build_model is new.plant.build_model
    assert [(s.name, s.integrator, s.dt, s.reduced_step) for s in old.plant.setups] == \
        [(s.name, s.integrator, s.dt, s.reduced_step) for s in new.plant.setups]
    with pytest.warns(DeprecationWarning, match=r"Mechanism\.compared is deprecated: read "
                      r"Mechanism\.defaults\.compared \(SweepDefaults\)"):
        assert old.compared == new.defaults.compared
    with pytest.warns(DeprecationWarning, match=r"Mechanism\.dt is deprecated: read it off "
                      r"Mechanism\.default_plant"):
        assert old.dt == 1e-3
    assert old.__reduce__() == (get_mechanism, ("pendulum",))
    result = run_validation(SweepConfig(mechanism=old, params=old.preset(), params_label="default",
                                        cases=2, duration=0.2, nthread=1))
    assert result.exit_code == 0
    for key in ("mujoco~redundant", "redundant~multipliers"):
        assert list(result.pairs[key].verdict) == ["consistent"] * 2, key


# ----------------------------------------------------------------------------- condition (3)
def _pendulum_case(phi0: float, phi_dot0: float, l: float = 0.4) -> list[float]:
    """(px, px_dot) of the pendulum at angle phi0 from the bottom, turning at phi_dot0."""
    return [l * math.sin(phi0), l * math.cos(phi0) * phi_dot0]


def test_a_case_that_comes_near_singular_fails_alike_on_every_model():
    """The pendulum thrown from 1.3 rad at 4 rad/s swings over the horizontal, where
    dF/dpy = 2 py vanishes: condition (3), |dF/dpy| / |dF/dq| = |cos(phi)|, falls below
    the mechanism's bound (1e-2) on MuJoCo and on both reduced forms, and the case gets
    the outcome near_singular with its smallest value; a case swinging low (0.3 rad)
    stays healthy, its smallest value cos(0.3) = 0.955 (to the sample grid)."""
    m = get_mechanism("pendulum")
    ics = np.array([_pendulum_case(1.3, 4.0), _pendulum_case(0.3, 0.0)])
    result = run_validation(SweepConfig(mechanism=m, params=m.preset(), params_label="t",
                                        ics=ics, ics_label="near", duration=0.5, nthread=1))
    for model, oc in result.outcomes.items():
        assert list(oc.outcome[:1]) == ["near_singular"], (model, oc.outcome)
        assert oc.outcome[1] != "near_singular"
        assert oc.min_conditioning[0] < m.model.singular_bound
        # The reduced forms check every control period (here the 10 ms sample) and
        # freeze a failed case at its last healthy state: the value reported is the
        # one the failing check saw.
        assert oc.min_conditioning[1] == pytest.approx(math.cos(0.3), abs=1e-3)


def test_the_summary_and_report_say_which_cases_came_near_singular(tmp_path):
    csv = tmp_path / "ics.csv"
    rows = [_pendulum_case(1.3, 4.0), _pendulum_case(0.3, 0.0)]
    csv.write_text("px,px_dot\n" + "\n".join(f"{a!r},{b!r}" for a, b in rows) + "\n")
    res = run_cli("validate", "--plugin", "fixtures.pendulum_plugin", "--mechanism", "pendulum",
                  "--ics", csv, "--duration", "0.5", "--no-logs", "--out", tmp_path / "run",
                  "--json")
    summary = json.loads(res.stdout)
    assert summary["outcomes"]["mujoco"]["near_singular_cases"] == 1
    assert summary["condition_3"]["bound"] == get_mechanism("pendulum").model.singular_bound
    assert any("singular" in w for w in summary["warnings"]), summary["warnings"]
    assert "near_singular" in (tmp_path / "run" / "report.md").read_text()
    assert "near a singularity" in res.stderr and "first is case 0" in res.stderr


# ----------------------------------------------------------------------------- drift
def test_a_reduced_run_that_drifts_off_its_constraint_is_flagged():
    """RK4 at 50 ms on the pendulum (h omega = 0.25) lets |F(q)| of the redundant form
    grow past the tolerance, 1e-8 of |dF/dq| (8e-9 m^2 here), within 2 s: the outcome
    drifted, on the reduced forms only (MuJoCo's loop is its own)."""
    m = get_mechanism("pendulum")
    config = SweepConfig(mechanism=m, params=m.preset(), params_label="t",
                         ics=np.array([_pendulum_case(0.6, 0.0)]), ics_label="drift",
                         duration=2.0, sample_period=0.1, reduced_step=0.1, nthread=1,
                         models=("mujoco", "redundant"))
    result = run_validation(config)
    assert list(result.outcomes["redundant"].outcome) == ["drifted"]
    assert list(result.outcomes["mujoco"].outcome) != ["drifted"]


# ----------------------------------------------------------------------------- top level
def test_version_names_the_harness_mujoco_and_python():
    import mujoco
    res = run_cli("--version")
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("harness ") and f"MuJoCo {mujoco.__version__}" in res.stdout


def test_a_bare_harness_prints_the_help_of_the_harness():
    res = run_cli()
    assert res.returncode == 0 and res.stderr == ""
    assert "usage: harness" in res.stdout and "validate" in res.stdout
    assert "mechanisms" in res.stdout.lower() and "constraints" in res.stdout
