"""The located switch of an actrange, measured: the figures docs/mjcf.md quotes.

    python examples/actrange_switch_orders.py

A clamped integrated-velocity servo (intvelocity, a' = u held until a = HI) on two
carts held at equal travel (tests/test_mjcf_actuator_dynamics.py's model), from rest
over 1 s, at eleven held inputs that put the switch t* = HI/u at different fractions of
the step. Printed: the worst error against the piecewise closed form (expm of each
piece) at h = 10, 5, 2.5 ms with the switch located and without (the state only clipped
after each step), and the self-convergence orders (log2 of successive differences at
h = 10 ms ... 0.625 ms) per input, the orders a Richardson error estimate relies on.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sl

from reduced_model.mjcf import derive_mjcf
from reduced_model.simulation import FormRunner

KP, KV, M, HI = 10.0, 2.0, 1.0, 0.0314159
XML = f"""
<mujoco model="carts"><option gravity="0 0 0" timestep="0.002" integrator="RK4"/>
  <worldbody>
    <body name="a"><joint name="x1" type="slide" axis="1 0 0"/>
      <inertial pos="0 0 0" mass="0.6" diaginertia="1 1 1"/></body>
    <body name="b" pos="0 1 0"><joint name="x2" type="slide" axis="1 0 0"/>
      <inertial pos="0 0 0" mass="0.4" diaginertia="1 1 1"/></body>
  </worldbody>
  <equality><joint joint1="x2" joint2="x1" polycoef="0 1 0 0 0"/></equality>
  <actuator><intvelocity name="iv" joint="x1" kp="{KP}" kv="{KV}" actrange="-0.01 {HI}"/>
  </actuator>
</mujoco>"""
INPUTS = np.linspace(0.0805, 0.1, 11)
T = 1.0


def closed_form(u: float) -> np.ndarray:
    """(x, v, a) at T: a' = u up to t* = HI/u, then a = HI."""
    ts = HI / u
    A = np.zeros((4, 4))
    A[0, 1] = 1.0
    A[1, :3] = [-KP / M, -KV / M, KP / M]
    A[2, 3] = u
    z = sl.expm(A * ts) @ [0, 0, 0, 1.0]
    B = np.array([[0, 1, 0], [-KP / M, -KV / M, KP * HI / M], [0, 0, 0]])
    y = sl.expm(B * (T - ts)) @ [z[0], z[1], 1.0]
    return np.array([y[0], y[1], HI])


def run(dm, h: float, locate: bool) -> np.ndarray:
    runner = FormRunner(dm.numeric(), dm.parameters)
    runner.locate_switches = locate
    s = dm.system
    order = runner.numeric.state_order
    z0 = np.zeros((len(INPUTS), len(order)))
    u = INPUTS.reshape(-1, 1)
    res = runner.simulate(z0, lambda t, z: u[:len(z)], duration=T, control_period=h,
                          substeps=1, sample_period=T, scheme="rk4")
    cols = [order.index(c) for c in (s.independent[0], s.independent_velocities[0],
                                     s.actuator_states[0])]
    return res.z[:, -1][:, cols]


def main() -> None:
    dm = derive_mjcf(XML)
    exact = np.array([closed_form(u) for u in INPUTS])
    hs = [1e-2 / 2**k for k in range(5)]
    for locate in (True, False):
        ends = [run(dm, h, locate) for h in hs]
        worst = [np.abs(e - exact).max() for e in ends[:3]]
        diffs = np.array([np.abs(ends[k + 1] - ends[k]).max(axis=1) for k in range(4)])
        orders = np.log2(diffs[:-1] / diffs[1:])
        label = "located" if locate else "clipped"
        print(f"{label}: worst error at h = 10, 5, 2.5 ms: "
              + ", ".join(f"{w:.2g}" for w in worst))
        print(f"{label}: self-convergence orders over the {len(INPUTS)} inputs: "
              f"{orders.min():.2f} to {orders.max():.2f}")


if __name__ == "__main__":
    main()
