"""A third mechanism defined only here gets `simulate` and `validate` with no edit
under harness/: a planar pendulum in Cartesian coordinates (px, py), one
constraint px^2 + py^2 = l^2, independent px, dependent py (near the bottom
py = -sqrt(l^2 - px^2) < 0, so condition (3) holds). Its MJCF is two slide
joints and a tendon equality holding the rod's length.

The module registers the mechanism when imported; the CLI imports it with
``--plugin test_mechanism_plugin`` (tests/ is on sys.path in these runs).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import sympy as sp

from harness.mechanisms import (Mechanism, RegionAxis, Role, StateVariable, get_mechanism,
                                register)
from reduced_model.constrained_system import ConstrainedSystem


@dataclass(frozen=True)
class PendulumParameters:
    m: float = field(default=0.5, metadata={"unit": "kg", "doc": "bob mass"})
    l: float = field(default=0.4, metadata={"unit": "m", "doc": "rod length"})
    g: float = field(default=9.81, metadata={"unit": "m/s^2", "doc": "gravity"})

    def replace(self, **changes):
        return dataclasses.replace(self, **changes)

    def as_dict(self):
        return dataclasses.asdict(self)


_px, _py, _vx, _vy = sp.symbols("px py px_dot py_dot", real=True)
_m, _l, _g = sp.symbols("m l g", positive=True)


def _system() -> ConstrainedSystem:
    return ConstrainedSystem(
        name="cartesian-pendulum", independent=(_px,), dependent=(_py,),
        velocities={_px: _vx, _py: _vy},
        kinetic_energy=_m * (_vx**2 + _vy**2) / 2, potential_energy=_m * _g * _py,
        constraints=(_px**2 + _py**2 - _l**2,), parameters=(_m, _l, _g))


_MJCF = """
<mujoco model="cartesian_pendulum">
  <option timestep="{dt}" integrator="RK4" gravity="0 -{g} 0"/>
  <worldbody>
    <site name="pivot" pos="0 0 0"/>
    <body name="bob">
      <joint name="px" type="slide" axis="1 0 0"/>
      <joint name="py" type="slide" axis="0 1 0"/>
      <inertial pos="0 0 0" mass="{m}" diaginertia="1e-6 1e-6 1e-6"/>
      <site name="tip"/>
    </body>
  </worldbody>
  <tendon><spatial name="rod"><site site="pivot"/><site site="tip"/></spatial></tendon>
  <equality>
    <tendon tendon1="rod" polycoef="{l} 0 0 0 0" solref="{tc} 1" solimp="0.9999 0.9999 0.001 0.5 2"/>
  </equality>
</mujoco>
"""


def _build_model(params, dt, integrator="RK4"):
    import mujoco
    spec = mujoco.MjSpec.from_string(_MJCF.format(dt=dt, g=params.g, m=params.m, l=params.l,
                                                  tc=2 * dt))
    spec.option.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{integrator.upper()}")
    return spec.compile()


def _nominal(params):
    phi = 0.6          # start 0.6 rad from the bottom, at rest
    return (np.array([params.l * math.sin(phi), -params.l * math.cos(phi)]), np.zeros(2))


PENDULUM = register(Mechanism(
    name="pendulum", title="planar pendulum in Cartesian coordinates (test plugin)",
    parameters=PendulumParameters, presets={"default": PendulumParameters()},
    default_preset="default", provenance={"default": "test values"},
    system=_system, parameter_vector=lambda p: np.array([p.m, p.l, p.g]),
    coordinates=(StateVariable("px", "m", Role.COORDINATE, "px", True),
                 StateVariable("py", "m", Role.COORDINATE, "py", False)),
    rates=(StateVariable("px_dot", "m/s", Role.RATE, "px", True),
           StateVariable("py_dot", "m/s", Role.RATE, "py", False)),
    nominal=_nominal, build_model=_build_model,
    region=(RegionAxis("px", 0.05), RegionAxis("px_dot", 0.2)),
    compared={"px": 1e-10, "py": 1e-10},
    duration=1.0, sample_period=1e-2, dt=1e-3, mujoco_order=2.0, reduced_step=1e-3,
    notes="test plugin: no actuator, no input"))


def _harness(*args, cwd):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(Path(__file__).parent)] + [p for p in os.environ.get("PYTHONPATH", "").split(
            os.pathsep) if p]))
    return subprocess.run([sys.executable, "-m", "harness.cli", *args, "--plugin",
                           "test_mechanism_plugin"], capture_output=True, text=True, cwd=cwd,
                          env=env, timeout=600)


def _minimal(phi0, t):
    """The minimal model l phi'' = -g sin phi, integrated tightly (the reference)."""
    from scipy.integrate import solve_ivp
    p = PendulumParameters()
    sol = solve_ivp(lambda _, y: [y[1], -p.g / p.l * math.sin(y[0])], (0, t[-1]), [phi0, 0.0],
                    t_eval=t, rtol=1e-12, atol=1e-12, method="DOP853")
    return p.l * np.sin(sol.y[0]), -p.l * np.cos(sol.y[0])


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
    x, y = _minimal(0.6, t)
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
    assert (tmp_path / "run" / "report.md").read_text().startswith("# planar pendulum")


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
        runs[label] = ((out / "cases.csv").read_bytes(), summary)
    assert runs["pool"][0] == runs["inline"][0]
    assert runs["pool"][1] == runs["inline"][1]
    res = _harness("validate", "--mechanism", "pendulum", "--workers", "-1",
                   "--out", str(tmp_path / "bad"), cwd=tmp_path)
    assert res.returncode == 2 and "--workers" in res.stderr and not (tmp_path / "bad").exists()
