r"""Forward sensitivities of a reduced model's runs, by the complex step.

For a real-analytic map :math:`z(p)` (a whole run: the right-hand sides, the RK4 or
ETDRK4 stages, the zero-order hold of a smooth law),

.. math:: \frac{\partial z}{\partial p}\,\delta p = \frac{\operatorname{Im} z(p + i h\,\delta p)}{h}
          + O(h^2),

with no subtractive cancellation, so :math:`h = 10^{-20}` gives the derivative to
round-off (Squire & Trapp, SIAM Review 40, 1998; Martins, Sturdza & Alonso, ACM TOMS
29, 2003). The complex run is the *same program* as the real one
(:mod:`reduced_model.rhs_program` rendered on complex128, :func:`~reduced_model.
rhs_program.complex_rendering`), so the sensitivities are those of the discrete map the
harness integrates, step for step: the variational equations of the right-hand sides
integrated by the same scheme, which is what central differences of whole runs
approximate (to their truncation, O(delta^2)). One complex run per direction costs
about two to three real runs.

What must be analytic: every elementary function the program calls (sin, cos, sqrt,
exp, log, ...: cmath's; atan2 by its derivative), and the law. A saturated input has
zero derivative: :func:`complex_law` applies the law to the real part and its
Jacobian (``law.jacobian``, -K where the input is inside its limits, 0 where it is
clipped) to the imaginary part. The pivoting of the eliminations compares moduli,
which equal the real parts' absolute values to O(h^2): the same pivots as the real run.
"""

from __future__ import annotations

import numpy as np

__all__ = ["COMPLEX_STEP", "complex_law", "LawWithoutJacobian"]

#: The imaginary step h (relative: directions are scaled to the parameters' own size).
COMPLEX_STEP = 1e-20


class LawWithoutJacobian(ValueError):
    """A control law whose derivative is unknown (no ``jacobian(t, z)``)."""


def complex_law(law):
    """`law` (``(t, z) -> u`` on reported states) for complex-step states: the real part
    of u is the law at the real state, its imaginary part the law's Jacobian times the
    state's imaginary part (the derivative the step carries)."""
    jacobian = getattr(law, "jacobian", None)
    if jacobian is None:
        raise LawWithoutJacobian(f"{type(law).__name__}: the law has no jacobian(t, z), so "
                                 "its derivative cannot be carried by a complex step")

    def controller(t, z, measured=None):
        z = np.asarray(z)
        u = np.asarray(law(t, z.real), dtype=float)
        if not np.iscomplexobj(z):
            return u
        du = np.einsum("bij,bj->bi", jacobian(t, z.real), z.imag)
        return u + 1j * du
    controller.control_period = law.control_period
    return controller
