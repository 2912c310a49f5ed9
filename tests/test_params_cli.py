"""Parameters, presets, TOML round trip and the `simulate` command of the reduced models."""

from __future__ import annotations

import json
import numpy as np
import pytest
from helpers.cli import run_cli as harness

from harness.mechanisms import get_mechanism
from harness.parameters import load, to_toml
from reduced_model.mechanisms.ballbeam import PRESETS
from reduced_model.parameters import ParameterError

STAND = get_mechanism("ballbeam")


def load_parameters(path):
    return load(STAND, path)


def test_presets_carry_provenance_and_published_figures():
    q = PRESETS["quanser"]
    assert (q.L, q.d, q.m, q.R, q.Ra, q.La, q.J0, q.b0) == (0.4255, 0.0254, 0.064, 0.0127, 2.6,
                                                           0.18e-3, 2.08e-3, 0.015)
    assert q.k1 == q.k2 == pytest.approx(70 * 0.00767)
    assert q.Ra / q.La == pytest.approx(1.444e4, rel=1e-3)
    m = PRESETS["michigan"]
    assert (m.m, m.R, m.d, m.L, m.J) == (0.11, 0.015, 0.03, 1.0, 9.99e-6)


@pytest.mark.parametrize("change,field", [({"L": 0.0}, "L"), ({"m": -1.0}, "m"),
                                          ({"d": 0.5}, "d"), ({"l": 0.01}, "d"),
                                          ({"b0": -0.1}, "b0"), ({"J": float("nan")}, "J")])
def test_invalid_values_name_the_field(change, field):
    with pytest.raises(ParameterError, match=f"^{field}="):
        PRESETS["quanser"].replace(**change)


def test_toml_round_trip(tmp_path):
    p = PRESETS["michigan"].replace(beam_mass=0.2)
    f = tmp_path / "p.toml"
    f.write_text(to_toml(STAND, p, preset="michigan"))
    assert load_parameters(f) == p
    f.write_text('preset = "quanser"\nm = 0.1\n')
    assert load_parameters(f) == PRESETS["quanser"].replace(m=0.1)
    f.write_text('mass = 0.1\n')
    with pytest.raises(ParameterError, match="unknown key"):
        load_parameters(f)


def test_params_command_prints_feedable_toml(tmp_path):
    res = harness("params", "--preset", "michigan", "--toml")
    assert res.returncode == 0
    f = tmp_path / "p.toml"
    f.write_text(res.stdout)
    assert load_parameters(f) == PRESETS["michigan"]
    res = harness("params", "--params", str(tmp_path / "missing.toml"))
    assert res.returncode == 2 and "--params" in res.stderr


def test_simulate_json_open_loop():
    res = harness("simulate", "--model", "redundant", "--ic", "r=0.25,theta=0.05",
                  "--voltage", "0.5", "--duration", "0.5", "--json")
    assert res.returncode == 0, res.stderr
    d = json.loads(res.stdout)
    keys = ("t", "r", "theta", "alpha", "rdot", "thetadot", "i", "e", "residual")
    lengths = {len(d[k]) for k in keys}
    assert lengths == {51}
    assert d["model"] == "redundant" and d["params"]["L"] == 0.4255
    assert d["r"][0] == 0.25 and d["theta"][0] == 0.05 and d["e"][0] == 0.5
    assert max(d["residual"]) < 1e-13
    # Held 0.5 V: the current starts at zero and rises towards (e - k1 thetadot)/Ra.
    assert d["i"][0] == 0.0 and d["i"][1] > 0


@pytest.mark.parametrize("args,arg", [(("--ic", "r=0.9"), "--ic"), (("--ic", "x=1"), "--ic"),
                                      (("--ic", "r=0.2", "--voltage", "50"), "--voltage"),
                                      (("--ic", "r=0.2", "--duration", "-1"), "--duration"),
                                      (("--ic", "r=0.2", "--sample", "0.0015"), "--sample")])
def test_simulate_bad_input_exits_2(args, arg):
    res = harness("simulate", *args)
    assert res.returncode == 2 and arg in res.stderr and res.stdout == ""


def test_simulate_closed_loop_reaches_set_point():
    res = harness("simulate", "--ic", "r=0.3,theta=0.0", "--r0", "0.2", "--duration", "8",
                  "--json", "--model", "multipliers")
    d = json.loads(res.stdout)
    # Slowest closed-loop pair is ~ -1.5 +- 1.4j: after 8 s the error has decayed
    # by exp(-12) of the initial 0.1 m.
    assert abs(d["r"][-1] - 0.2) < 1e-4
    assert max(np.abs(d["e"])) <= PRESETS["quanser"].voltage_limit
