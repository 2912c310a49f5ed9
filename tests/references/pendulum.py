"""The reference for the test plugin's pendulum (:mod:`fixtures.pendulum_plugin`): the
minimal model in the angle phi from the bottom, l phi'' = -g sin(phi) + F cos(phi) / m,
integrated tightly by DOP853. It shares nothing with the engine's Cartesian statement
(two coordinates, one constraint, redundant or multiplier form)."""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

__all__ = ["minimal", "minimal_closed_loop"]


def minimal(phi0: float, t: np.ndarray, *, l: float = 0.4, g: float = 9.81):
    """(px, py) at the times `t` of the pendulum released from rest at `phi0`."""
    sol = solve_ivp(lambda _, y: [y[1], -g / l * math.sin(y[0])], (0, t[-1]), [phi0, 0.0],
                    t_eval=t, rtol=1e-12, atol=1e-12, method="DOP853")
    return l * np.sin(sol.y[0]), -l * np.cos(sol.y[0])


def minimal_closed_loop(law, phi0: float, phi_dot0: float, t_end: float, *, m: float = 0.5,
                        l: float = 0.4, g: float = 9.81) -> np.ndarray:
    """(phi, phi_dot) at every control period under `law` (a batched law on the reported
    columns px, py, px_dot, py_dot): the law applied to px = l sin(phi), px_dot = l cos(phi)
    phi_dot at the start of every period and held, each period integrated tightly."""
    y = np.array([phi0, phi_dot0])
    out = [y]
    for k in range(int(round(t_end / law.control_period))):
        zc = np.array([[l * math.sin(y[0]), 0.0, l * math.cos(y[0]) * y[1], 0.0]])
        force = float(law(k * law.control_period, zc)[0, 0])
        sol = solve_ivp(lambda _, s: [s[1], (-m * g * math.sin(s[0])
                                             + force * math.cos(s[0])) / (m * l)],
                        (0.0, law.control_period), y, rtol=1e-12, atol=1e-13, method="DOP853")
        y = sol.y[:, -1]
        out.append(y)
    return np.array(out)
