"""Compiled (numba) kernels: whole ETDRK4 control periods of a batch in one call.

The NumPy path (:mod:`reduced_model.numeric`) evaluates each right-hand side
as a few hundred array operations, whose per-call overhead dominates for the
batch sizes of a sweep. Here the same program (:mod:`reduced_model.rhs_program`:
the same expressions, eliminations and sums) is rendered as scalar code inside
a loop over the batch rows, and the ETDRK4 stages run inside the kernel, so one
Python call advances every case by a whole control period. Each row is computed
on its own, in a fixed order and without fast-math, so a case's result does not
depend on the batch it runs in, and equals the NumPy path's bit for bit (see
rhs_program for the elementary functions this holds for).

The module source is generated once per system definition into the code
cache (see :mod:`reduced_model.codegen`) and imported from there, so numba's
own on-disk cache (``cache=True``) keeps the machine code between processes.
"""

from __future__ import annotations

import importlib.util
import sys
from functools import lru_cache

from . import codegen, rhs_program

__all__ = ["kernels_for"]

KERNEL_VERSION = "7"


def _source(system, state_order, complex_: bool = False) -> str:
    # The right-hand sides (reduced_model.rhs_program, the same program as the NumPy
    # path's), then whole periods of ETDRK4 steps over them.
    template = """
@njit(cache=True, error_model="numpy")
def NAME(z, u, p, nsteps, c, E, E2, Q, f1, f2, f3):
    # nsteps ETDRK4 steps with u held: dz/dt = c z + N(z), N = rhs - c z.
    nb, dim = z.shape
    Nz = np.empty((nb, dim)); Na = np.empty((nb, dim)); Nb = np.empty((nb, dim))
    Nc = np.empty((nb, dim)); a = np.empty((nb, dim)); w = np.empty((nb, dim))
    for _ in range(nsteps):
        RHS(z, u, p, Nz)
        for b in range(nb):
            for j in range(dim):
                Nz[b, j] -= c[j] * z[b, j]
                a[b, j] = E2[j] * z[b, j] + Q[j] * Nz[b, j]
        RHS(a, u, p, Na)
        for b in range(nb):
            for j in range(dim):
                Na[b, j] -= c[j] * a[b, j]
                w[b, j] = E2[j] * z[b, j] + Q[j] * Na[b, j]
        RHS(w, u, p, Nb)
        for b in range(nb):
            for j in range(dim):
                Nb[b, j] -= c[j] * w[b, j]
                w[b, j] = E2[j] * a[b, j] + Q[j] * (2.0 * Nb[b, j] - Nz[b, j])
        RHS(w, u, p, Nc)
        for b in range(nb):
            for j in range(dim):
                Nc[b, j] -= c[j] * w[b, j]
                z[b, j] = (E[j] * z[b, j] + f1[j] * Nz[b, j]
                           + 2.0 * f2[j] * (Na[b, j] + Nb[b, j]) + f3[j] * Nc[b, j])
    return z
"""
    # The same stages where the linear part is zero (classical RK4: c = 0, E = E2 = 1),
    # without its multiplications: the same values (1.0 z is z, and z - 0 z is z for
    # finite z, up to the sign of a zero), a twentieth less work per step.
    rk4 = """
@njit(cache=True, error_model="numpy")
def NAME_rk4(z, u, p, nsteps, Q, f1, f2, f3):
    # nsteps classical RK4 steps with u held (ETDRK4 with no linear part).
    nb, dim = z.shape
    Nz = np.empty((nb, dim)); Na = np.empty((nb, dim)); Nb = np.empty((nb, dim))
    Nc = np.empty((nb, dim)); a = np.empty((nb, dim)); w = np.empty((nb, dim))
    for _ in range(nsteps):
        RHS(z, u, p, Nz)
        for b in range(nb):
            for j in range(dim):
                a[b, j] = z[b, j] + Q[j] * Nz[b, j]
        RHS(a, u, p, Na)
        for b in range(nb):
            for j in range(dim):
                w[b, j] = z[b, j] + Q[j] * Na[b, j]
        RHS(w, u, p, Nb)
        for b in range(nb):
            for j in range(dim):
                w[b, j] = a[b, j] + Q[j] * (2.0 * Nb[b, j] - Nz[b, j])
        RHS(w, u, p, Nc)
        for b in range(nb):
            for j in range(dim):
                z[b, j] = (z[b, j] + f1[j] * Nz[b, j]
                           + 2.0 * f2[j] * (Na[b, j] + Nb[b, j]) + f3[j] * Nc[b, j])
    return z
"""
    step = "".join(t.replace("NAME", f"{form}_period").replace("RHS", f"{form}_rhs")
                   for form in ("redundant", "multiplier") for t in (template, rk4))
    # Whole stretches of periods under the state-feedback law, on real states only.
    interval = (INTERVAL.replace("NAME", "redundant").replace("PERIOD", "redundant_period")
                + INTERVAL.replace("NAME", "multiplier").replace("PERIOD", "multiplier_period"))
    if complex_:
        # Complex-step derivatives (reduced_model.sensitivity): complex states, inputs and
        # parameters through the same stages; the ETDRK4 coefficients stay real.
        step = step.replace("np.empty((nb, dim))", "np.empty((nb, dim), dtype=np.complex128)")
        return rhs_program.complex_rendering(system, state_order) + step
    return rhs_program.renderings(system, state_order)[0] + step + interval


#: `nper` control periods in one call under the LQR state-feedback law
#: u = clip(u0 - K (z[idx] - ref), lo, hi), evaluated on each row at every period's start
#: as reduced_model.control.StateFeedback evaluates it (the same sums in the same order,
#: the same clipping, NaN passing through), then held for `nsteps` steps of PERIOD
#: (PERIOD_rk4 with `rk4`, the linear part zero).
#: Zout[k] receives the states after period k; the caller checks them afterwards.
INTERVAL = """
@njit(cache=True, error_model="numpy")
def NAME_interval(z, p, nper, nsteps, rk4, c, E, E2, Q, f1, f2, f3, K, idx, ref, u0, lo, hi,
                  Zout):
    nb = z.shape[0]
    nu = u0.shape[0]
    nk = idx.shape[0]
    u = np.empty((nb, nu))
    for k in range(nper):
        for b in range(nb):
            for j in range(nu):
                acc = (z[b, idx[0]] - ref[0]) * K[j, 0]
                for m in range(1, nk):
                    acc = acc + (z[b, idx[m]] - ref[m]) * K[j, m]
                v = u0[j] - acc
                v = lo[j] if v < lo[j] else v
                v = hi[j] if v > hi[j] else v
                u[b, j] = v
        if rk4:
            PERIOD_rk4(z, u, p, nsteps, Q, f1, f2, f3)
        else:
            PERIOD(z, u, p, nsteps, c, E, E2, Q, f1, f2, f3)
        Zout[k] = z
    return Zout
"""


def _kernel_key(system, state_order: tuple, complex_: bool = False) -> str:
    return (f"kernels:{KERNEL_VERSION}.{rhs_program.PROGRAM_VERSION}:{system.fingerprint()}:"
            f"{[str(s) for s in state_order]}" + (":complex" if complex_ else ""))


def is_compiled(system, state_order: tuple, function: str) -> bool:
    """Whether numba's on-disk cache already holds machine code for `function` of the
    system's kernel module (False too when the module was never generated)."""
    digest = codegen.cache_digest(_kernel_key(system, state_order))
    return any((codegen.cache_dir() / "__pycache__").glob(f"{digest}.{function}-*.nbi"))


@lru_cache(maxsize=None)
def kernels_for(system, state_order: tuple, complex_: bool = False):
    """The compiled module of `system` (attributes redundant_rhs, multiplier_rhs,
    redundant_period, multiplier_period), or None when numba is unavailable;
    `complex_`: the complex-step rendering (complex128 states, inputs, parameters)."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return None
    key = _kernel_key(system, state_order, complex_)
    source = codegen.cached_module(key, lambda: _source(system, state_order, complex_))
    digest = codegen.cache_digest(key)
    path = codegen.cache_dir() / f"{digest}.py"
    if not path.exists():  # read-only cache: fall back to a private temporary copy
        import tempfile
        path = codegen.Path(tempfile.mkdtemp()) / f"{digest}.py"
        path.write_text(source)
    name = f"_reduced_model_kernels_{digest}"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module
