"""Compiled (numba) kernels: whole ETDRK4 control periods of a batch in one call.

The NumPy path (:mod:`reduced_model.numeric`) evaluates each right-hand side
as a few hundred array operations, whose per-call overhead dominates for the
batch sizes of a sweep. Here the same derived expressions (same `Derivation`,
same common subexpressions) are emitted as scalar code inside a loop over the
batch rows, and the ETDRK4 stages run inside the kernel, so one Python call
advances every case by a whole control period. Each row is computed on its
own, in a fixed order and without fast-math, so a case's result does not
depend on the batch it runs in.

The module source is generated once per system definition into the code
cache (see :mod:`reduced_model.codegen`) and imported from there, so numba's
own on-disk cache (``cache=True``) keeps the machine code between processes.
"""

from __future__ import annotations

import importlib.util
import sys
from functools import lru_cache

import sympy as sp
from sympy.printing.numpy import NumPyPrinter

from . import codegen
from .constrained_system import Derivation

__all__ = ["kernels_for"]

KERNEL_VERSION = "3"


class _ScalarPrinter(NumPyPrinter):
    """Scalar math for numba: math.sin etc. instead of numpy ufuncs on arrays."""

    def __init__(self):
        super().__init__({"fully_qualified_modules": False, "inline": True})


def _lines_for(exprs, printer, indent):
    reps, reduced = sp.cse(list(exprs), symbols=sp.numbered_symbols("_c"), optimizations="basic")
    out = [f"{indent}{printer.doprint(s)} = {printer.doprint(e)}" for s, e in reps]
    return out, [printer.doprint(e) for e in reduced]


def _flat(m):
    return [m[i, j] for i in range(m.rows) for j in range(m.cols)]


def _store(name, rows, cols, values, indent):
    """Lines ``name[i, j] = <next value>`` (row-major; ``name[i]`` when cols is None)."""
    if cols is None:
        return [f"{indent}{name}[{i}] = {next(values)}" for i in range(rows)]
    return [f"{indent}{name}[{i}, {j}] = {next(values)}" for i in range(rows) for j in range(cols)]


def _symbolic_redundant(s, der, pr, pos, params, unpack, ind):
    n, m, k = s.n, s.m, len(s.actuator_states)
    B = der.dependent_velocity_matrix
    exprs = (_flat(der.shulgin_mass_matrix) + list(der.shulgin_forcing) + _flat(B)
             + list(der.actuator_rates_reduced))
    body, res = _lines_for(exprs, pr, ind)
    red = ["@njit(cache=True)", "def redundant_rhs(z, u, p, out):",
           f"    _M = np.empty(({n}, {n}))", f"    _f = np.empty({n})",
           "    for b in range(z.shape[0]):"]
    red += params + unpack(pos)
    red += [f"{ind}{pr.doprint(sym)} = u[b, {j}]" for j, sym in enumerate(s.inputs)]
    red += body
    it = iter(res)
    red += _store("_M", n, n, it, ind) + _store("_f", n, None, it, ind)
    Bexpr = [[next(it) for _ in range(n)] for _ in range(m)]
    rates = [next(it) for _ in range(k)]
    red.append(f"{ind}_solve(_M, _f, {n})")
    for j, q in enumerate(s.independent):
        red.append(f"{ind}out[b, {pos[q]}] = {pr.doprint(s.velocities[q])}")
        red.append(f"{ind}out[b, {pos[s.velocities[q]]}] = _f[{j}]")
    for sig, q in enumerate(s.dependent):
        terms = " + ".join(f"({Bexpr[sig][j]}) * {pr.doprint(v)}"
                           for j, v in enumerate(s.independent_velocities))
        red.append(f"{ind}out[b, {pos[q]}] = {terms}")
    for j, x in enumerate(s.actuator_states):
        red.append(f"{ind}out[b, {pos[x]}] = {rates[j]}")
    return red


def _projected_redundant(s, der, pr, pos, params, unpack, ind):
    """Shulgin's form through S^T (M qdd - h) = 0, S = [I; B], B solved per row
    (see ConstrainedSystem.shulgin): the same equations as the symbolic path."""
    n, m, k = s.n, s.m, len(s.actuator_states)
    nm = n + m
    red = ["@njit(cache=True)", "def redundant_rhs(z, u, p, out):",
           f"    _Fq = np.empty(({m}, {nm}))", f"    _Fd = np.empty(({m}, {m}))",
           f"    _B = np.empty(({m}, {n}))", f"    _col = np.empty({m})",
           f"    _M = np.empty(({nm}, {nm}))", f"    _h = np.empty({nm})",
           f"    _gam = np.empty({m})", f"    _c = np.empty({nm})",
           f"    _Ms = np.empty(({n}, {n}))", f"    _f = np.empty({n})",
           f"    _S = np.zeros(({nm}, {n}))",
           "    for b in range(z.shape[0]):"]
    red += params + unpack(pos)
    red += [f"{ind}{pr.doprint(sym)} = u[b, {j}]" for j, sym in enumerate(s.inputs)]
    body, res = _lines_for(_flat(der.constraint_jacobian), pr, ind)
    red += body
    red += _store("_Fq", m, nm, iter(res), ind)
    vel_i = [pr.doprint(v) for v in s.independent_velocities]
    red += [
        f"{ind}# B = -F_qd^-1 F_qi, column by column",
        f"{ind}for _j in range({n}):",
        f"{ind}    for _r in range({m}):",
        f"{ind}        _col[_r] = -_Fq[_r, _j]",
        f"{ind}        for _s in range({m}):",
        f"{ind}            _Fd[_r, _s] = _Fq[_r, {n} + _s]",
        f"{ind}    _solve(_Fd, _col, {m})",
        f"{ind}    for _r in range({m}):",
        f"{ind}        _B[_r, _j] = _col[_r]",
    ]
    for sig, v in enumerate(s.dependent_velocities):
        terms = " + ".join(f"_B[{sig}, {j}] * {vel_i[j]}" for j in range(n))
        red.append(f"{ind}{pr.doprint(v)} = {terms}")
    exprs = (_flat(der.full_mass_matrix) + list(der.full_forcing)
             + list(der.constraint_acceleration_bias) + [sp.sympify(r) for r in s.actuator_rates])
    body, res = _lines_for(exprs, pr, ind)
    red += body
    it = iter(res)
    red += (_store("_M", nm, nm, it, ind) + _store("_h", nm, None, it, ind)
            + _store("_gam", m, None, it, ind))
    rates = [next(it) for _ in range(k)]
    red += [
        f"{ind}# c = [0; F_qd^-1 gamma], qdd = S qdd_i - c",
        f"{ind}for _r in range({m}):",
        f"{ind}    _col[_r] = _gam[_r]",
        f"{ind}    for _s in range({m}):",
        f"{ind}        _Fd[_r, _s] = _Fq[_r, {n} + _s]",
        f"{ind}_solve(_Fd, _col, {m})",
        f"{ind}for _j in range({n}):",
        f"{ind}    _c[_j] = 0.0",
        f"{ind}    _S[_j, _j] = 1.0",
        f"{ind}for _r in range({m}):",
        f"{ind}    _c[{n} + _r] = _col[_r]",
        f"{ind}    for _j in range({n}):",
        f"{ind}        _S[{n} + _r, _j] = _B[_r, _j]",
        f"{ind}# M* = S^T M S, f* = S^T (h + M c)",
        f"{ind}for _a in range({nm}):",
        f"{ind}    acc = _h[_a]",
        f"{ind}    for _e in range({nm}):",
        f"{ind}        acc += _M[_a, _e] * _c[_e]",
        f"{ind}    _h[_a] = acc",
        f"{ind}for _i in range({n}):",
        f"{ind}    acc = 0.0",
        f"{ind}    for _a in range({nm}):",
        f"{ind}        acc += _S[_a, _i] * _h[_a]",
        f"{ind}    _f[_i] = acc",
        f"{ind}    for _j in range({n}):",
        f"{ind}        acc2 = 0.0",
        f"{ind}        for _a in range({nm}):",
        f"{ind}            row = 0.0",
        f"{ind}            for _e in range({nm}):",
        f"{ind}                row += _M[_a, _e] * _S[_e, _j]",
        f"{ind}            acc2 += _S[_a, _i] * row",
        f"{ind}        _Ms[_i, _j] = acc2",
        f"{ind}_solve(_Ms, _f, {n})",
    ]
    for j, q in enumerate(s.independent):
        red.append(f"{ind}out[b, {pos[q]}] = {pr.doprint(s.velocities[q])}")
        red.append(f"{ind}out[b, {pos[s.velocities[q]]}] = _f[{j}]")
    for sig, q in enumerate(s.dependent):
        red.append(f"{ind}out[b, {pos[q]}] = {pr.doprint(s.dependent_velocities[sig])}")
    for j, x in enumerate(s.actuator_states):
        red.append(f"{ind}out[b, {pos[x]}] = {rates[j]}")
    return red


def _source(system, state_order) -> str:
    s = system
    der = Derivation(s)
    pr = _ScalarPrinter()
    n, m, k = s.n, s.m, len(s.actuator_states)
    pos = {sym: j for j, sym in enumerate(state_order)}
    mpos = {sym: j for j, sym in enumerate(tuple(state_order) + s.dependent_velocities)}
    ind = "        "
    head = ["import math", "import numpy as np", "from numba import njit", "",
            "sin, cos, tan, sqrt, exp, log = math.sin, math.cos, math.tan, math.sqrt, math.exp, math.log",
            "arcsin, arccos, arctan, arctan2 = math.asin, math.acos, math.atan, math.atan2", "",
            "@njit(cache=True)",
            "def _solve(A, b, nn):",
            "    # Gaussian elimination with partial pivoting, in place (small systems).",
            "    for c in range(nn):",
            "        piv = c",
            "        for r in range(c + 1, nn):",
            "            if abs(A[r, c]) > abs(A[piv, c]):",
            "                piv = r",
            "        if piv != c:",
            "            for j in range(nn):",
            "                A[c, j], A[piv, j] = A[piv, j], A[c, j]",
            "            b[c], b[piv] = b[piv], b[c]",
            "        for r in range(c + 1, nn):",
            "            f = A[r, c] / A[c, c]",
            "            for j in range(c, nn):",
            "                A[r, j] -= f * A[c, j]",
            "            b[r] -= f * b[c]",
            "    for c in range(nn - 1, -1, -1):",
            "        acc = b[c]",
            "        for j in range(c + 1, nn):",
            "            acc -= A[c, j] * b[j]",
            "        b[c] = acc / A[c, c]",
            ""]
    params = [f"{ind}{pr.doprint(sym)} = p[{j}]" for j, sym in enumerate(s.parameters)]

    def unpack(order, extra_vel=()):
        lines = []
        for sym, j in order.items():
            lines.append(f"{ind}{pr.doprint(sym)} = z[b, {j}]")
        return lines

    # --- redundant form -----------------------------------------------------------
    if s.shulgin == "projected":
        red = _projected_redundant(s, der, pr, pos, params, unpack, ind)
    else:
        red = _symbolic_redundant(s, der, pr, pos, params, unpack, ind)
    # --- multiplier form (Lyapunov's elimination) ------------------------------------
    nm = n + m
    exprs = (_flat(der.full_mass_matrix) + list(der.full_forcing) + _flat(der.constraint_jacobian)
             + list(der.constraint_acceleration_bias) + [sp.sympify(r) for r in s.actuator_rates])
    body, res = _lines_for(exprs, pr, ind)
    mul = ["@njit(cache=True)", "def multiplier_rhs(z, u, p, out):",
           f"    _M = np.empty(({nm}, {nm}))", f"    _Mc = np.empty(({nm}, {nm}))",
           f"    _h = np.empty({nm})", f"    _Fq = np.empty(({m}, {nm}))", f"    _gam = np.empty({m})",
           f"    _X = np.empty(({nm}, {m}))", f"    _col = np.empty({nm})",
           f"    _S = np.empty(({m}, {m}))", f"    _lam = np.empty({m})",
           "    for b in range(z.shape[0]):"]
    mul += params + unpack(mpos)
    mul += [f"{ind}{pr.doprint(sym)} = u[b, {j}]" for j, sym in enumerate(s.inputs)]
    mul += body
    it = iter(res)
    mul += (_store("_M", nm, nm, it, ind) + _store("_h", nm, None, it, ind)
            + _store("_Fq", m, nm, it, ind) + _store("_gam", m, None, it, ind))
    rates = [next(it) for _ in range(k)]
    mul += [
        f"{ind}# 1. M^-1 h and M^-1 Fq^T",
        f"{ind}_Mc[:, :] = _M",
        f"{ind}_solve(_Mc, _h, {nm})",
        f"{ind}for _s in range({m}):",
        f"{ind}    _Mc[:, :] = _M",
        f"{ind}    for _j in range({nm}):",
        f"{ind}        _col[_j] = _Fq[_s, _j]",
        f"{ind}    _solve(_Mc, _col, {nm})",
        f"{ind}    for _j in range({nm}):",
        f"{ind}        _X[_j, _s] = _col[_j]",
        f"{ind}# 2-4. Fq qdd + gamma = 0 solved for lambda",
        f"{ind}for _i in range({m}):",
        f"{ind}    acc = -_gam[_i]",
        f"{ind}    for _j in range({nm}):",
        f"{ind}        acc -= _Fq[_i, _j] * _h[_j]",
        f"{ind}    _lam[_i] = acc",
        f"{ind}    for _s in range({m}):",
        f"{ind}        acc2 = 0.0",
        f"{ind}        for _j in range({nm}):",
        f"{ind}            acc2 += _Fq[_i, _j] * _X[_j, _s]",
        f"{ind}        _S[_i, _s] = acc2",
        f"{ind}_solve(_S, _lam, {m})",
        f"{ind}# 5. accelerations",
        f"{ind}for _j in range({nm}):",
        f"{ind}    acc = _h[_j]",
        f"{ind}    for _s in range({m}):",
        f"{ind}        acc += _X[_j, _s] * _lam[_s]",
        f"{ind}    _col[_j] = acc",
    ]
    for j, q in enumerate(s.coordinates):
        mul.append(f"{ind}out[b, {mpos[q]}] = {pr.doprint(s.velocities[q])}")
        mul.append(f"{ind}out[b, {mpos[s.velocities[q]]}] = _col[{j}]")
    for j, x in enumerate(s.actuator_states):
        mul.append(f"{ind}out[b, {mpos[x]}] = {rates[j]}")

    template = """
@njit(cache=True)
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
    step = (template.replace("NAME", "redundant_period").replace("RHS", "redundant_rhs")
            + template.replace("NAME", "multiplier_period").replace("RHS", "multiplier_rhs"))
    return "\n".join(head + red + [""] + mul + [""]) + step


def _kernel_key(system, state_order: tuple) -> str:
    return f"kernels:{KERNEL_VERSION}:{system.fingerprint()}:{[str(s) for s in state_order]}"


def is_compiled(system, state_order: tuple, function: str) -> bool:
    """Whether numba's on-disk cache already holds machine code for `function` of the
    system's kernel module (False too when the module was never generated)."""
    digest = codegen.cache_digest(_kernel_key(system, state_order))
    return any((codegen.cache_dir() / "__pycache__").glob(f"{digest}.{function}-*.nbi"))


@lru_cache(maxsize=None)
def kernels_for(system, state_order: tuple):
    """The compiled module of `system` (attributes redundant_rhs, multiplier_rhs,
    redundant_period, multiplier_period), or None when numba is unavailable."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return None
    key = _kernel_key(system, state_order)
    source = codegen.cached_module(key, lambda: _source(system, state_order))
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
