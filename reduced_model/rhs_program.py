"""The right-hand sides of both forms as one program, rendered twice.

The same derived expressions (one ``sympy.cse`` over each form's matrices), the
same elimination (Gaussian, partial pivoting, in a fixed order) and the same
sums, written once and rendered

* per row, as scalar code inside a loop over the batch, for numba
  (:mod:`reduced_model.fast_kernels` compiles it); and
* per column, as NumPy array operations over the whole batch
  (:class:`reduced_model.numeric.NumericModel` runs it when numba is absent,
  and every caller of ``NumericModel.redundant_rhs`` / ``multiplier_rhs``).

Both renderings perform the same IEEE-754 operations on every row in the same
order, so they agree bit for bit, provided each elementary function is the same
in both. It is for ``+ - * /``, ``sqrt`` (correctly rounded everywhere) and for
``sin``/``cos`` (NumPy's float64 loops give libm's results, as numba does; the
stand's right-hand sides use them and are checked bit for bit in
tests/test_reduced_model.py). Powers with integer exponents are printed as
multiplication chains (``x*x*x``), the same in both, instead of ``pow`` (NumPy's
vectorized ``power`` and libm's differ in the last bit); half-integer exponents
as chains of ``sqrt``. Other elementary functions (exp, log, tan, the inverse
trigonometric ones) and other exponents go to NumPy's SIMD loops on one side and
libm on the other, which may differ by an ulp; none of the mechanisms here uses
them. ``Min``/``Max`` (a force clamp) are printed as ``_max(a, b)``/``_min(a, b)``, a
selection of one operand (a where a > b, resp. a < b, on the real parts, or a is NaN;
else b), the same in both renderings, so bit for bit too; on complex numbers the
selected operand keeps its imaginary part (the derivative of the branch taken); one
definition for every rendering, :mod:`reduced_model.selections`.
"""

from __future__ import annotations

import re

import sympy as sp
from sympy.printing.numpy import NumPyPrinter
from sympy.printing.precedence import PRECEDENCE

from . import codegen
from .constrained_system import ConstraintKinematics, MultiplierForm, RedundantForm
from .selections import NUMPY_SOURCE, SCALAR_SOURCE, SelectionPrinter

__all__ = ["renderings", "complex_rendering", "PROGRAM_VERSION"]

#: Bump when the program's text changes, to invalidate cached renderings.
PROGRAM_VERSION = "9"

_MAX_CHAIN = 16  # |exponent| up to which an integer power is a multiplication chain

#: numba's decorator for every kernel: IEEE semantics for a division by zero (inf or
#: NaN, as NumPy), not Python's ZeroDivisionError, so a singular case fails alone.
_NJIT = '@njit(cache=True, error_model="numpy")'


class _Printer(SelectionPrinter, NumPyPrinter):
    """Unqualified function names (the rendering's header binds them) and powers
    as the same multiplication chains in both renderings."""

    def __init__(self):
        super().__init__({"fully_qualified_modules": False, "inline": True})

    def _chain(self, base, n: int) -> str:
        """base**n, n >= 1, as one parenthesized factor."""
        if n == 1:
            return self.parenthesize(base, PRECEDENCE["Atom"])
        if base.is_Symbol:
            return "(" + "*".join([self._print(base)] * n) + ")"
        return f"_ipow({self._print(base)}, {n})"

    def _print_Pow(self, expr, rational=False):
        base, e = expr.base, expr.exp
        if e.is_Integer or (e.is_Float and float(e).is_integer()):
            n = int(e)
            if 1 <= abs(n) <= _MAX_CHAIN:
                chain = self._chain(base, abs(n))
                return chain if n > 0 else f"(1.0/{chain})"
        if e.is_Rational and e.q == 2 and 3 <= abs(e.p) <= _MAX_CHAIN:
            root = f"sqrt({self._print(base)})"
            chain = f"_ipow({root}, {abs(e.p)})"
            return chain if e.p > 0 else f"(1.0/{chain})"
        return super()._print_Pow(expr, rational=rational)


def _flat(m):
    return [m[i, j] for i in range(m.rows) for j in range(m.cols)]


class _Render:
    """How one rendering spells the program's pieces.

    ``scalar``: the numba kernel, one row ``_b`` at a time, work arrays per row.
    Otherwise NumPy: every name is a column over the batch, work arrays carry the
    batch as their first axis.
    """

    def __init__(self, scalar: bool, complex_: bool = False):
        self.scalar = scalar
        self.complex = complex_
        self.ind = " " * (8 if scalar else 4)

    def a(self, name: str, *idx) -> str:
        """An element of a work array."""
        inner = ", ".join(str(i) for i in idx)
        return f"{name}[{inner}]" if self.scalar else f"{name}[:, {inner}]"

    def row(self, array: str, j) -> str:
        """Entry j of the current row of z, u or out."""
        return f"{array}[_b, {j}]" if self.scalar else f"{array}[:, {j}]"

    def alloc(self, name: str, shape: tuple[int, ...], zero: bool = False) -> str:
        fn = "np.zeros" if zero else "np.empty"
        dims = shape if self.scalar else ("_nb",) + shape
        # numba's kernels are typed: the complex-step rendering's work arrays are
        # complex; NumPy's take the arguments' dtype (float64 in every run).
        dtype = ("np.complex128" if self.complex else "np.float64") if self.scalar else "_dt"
        return f"    {name} = {fn}(({', '.join(str(d) for d in dims)},), dtype={dtype})"

    def copy(self, expr: str) -> str:
        return expr if self.scalar else f"{expr}.copy()"


class _Program:
    """Both forms' right-hand sides of one system; `r` chooses the rendering. The
    common subexpressions are computed once and shared by the renderings."""

    def __init__(self, system, state_order):
        _check_names(system)
        self.s = system
        kin = ConstraintKinematics(system)
        self.kin = kin
        self.red, self.mul = RedundantForm(system, kin), MultiplierForm(system, kin)
        self.pr = _Printer()
        self.r = _Render(scalar=True)
        self.pos = {sym: j for j, sym in enumerate(state_order)}
        self.mpos = {sym: j for j, sym in enumerate(tuple(state_order) + system.dependent_velocities)}
        self._cse: dict = {}

    # -- pieces -------------------------------------------------------------------
    def cse(self, exprs):
        key = tuple(exprs)
        if key not in self._cse:
            self._cse[key] = sp.cse(list(exprs), symbols=sp.numbered_symbols("_c"),
                                    optimizations="basic")
        reps, reduced = self._cse[key]
        ind, pr = self.r.ind, self.pr
        lines = [f"{ind}{pr.doprint(s)} = {pr.doprint(e)}" for s, e in reps]
        return lines, iter([pr.doprint(e) for e in reduced])

    def store(self, name, rows, cols, values):
        ind, a = self.r.ind, self.r.a
        if cols is None:
            return [f"{ind}{a(name, i)} = {next(values)}" for i in range(rows)]
        return [f"{ind}{a(name, i, j)} = {next(values)}" for i in range(rows) for j in range(cols)]

    def head(self, name, allocs, order):
        r, s, pr = self.r, self.s, self.pr
        if r.scalar:
            lines = [_NJIT, f"def {name}(_z, _u, _p, _out):"]
            lines += [r.alloc(*spec) for spec in allocs]
            # The parameters are read once, outside the loop over the rows: the compiler
            # cannot hoist the loads itself (`_p` might alias `_out`), and with them out
            # of the loop the terms of parameters alone leave it too (the same operations
            # in the same order: the results do not change).
            lines += [f"    {pr.doprint(sym)} = _p[{j}]" for j, sym in enumerate(s.parameters)]
            lines.append("    for _b in range(_z.shape[0]):")
        else:
            lines = [f"def {name}(_z, _u, _p):", "    _nb = _z.shape[0]",
                     "    _dt = np.result_type(_z, _u, _p)", "    _out = np.empty(_z.shape, dtype=_dt)"]
            lines += [r.alloc(*spec) for spec in allocs]
            lines += [f"{r.ind}{pr.doprint(sym)} = _p[{j}]" for j, sym in enumerate(s.parameters)]
        lines += [f"{r.ind}{pr.doprint(sym)} = {r.row('_z', j)}" for sym, j in order.items()]
        lines += [f"{r.ind}{pr.doprint(sym)} = {r.row('_u', j)}"
                  for j, sym in enumerate(s.inputs)]
        return lines

    def tail(self):
        return [] if self.r.scalar else ["    return _out"]

    def loops(self, text: str):
        """Structural code written once with A(name, i, j) for work-array elements."""
        out = []
        for line in text.strip("\n").split("\n"):
            out.append(self.r.ind + _expand(line, self.r))
        return out

    # -- Shulgin's form -----------------------------------------------------------
    def redundant(self):
        return self._projected() if self.s.shulgin == "projected" else self._symbolic()

    def _symbolic(self):
        s, red, pr, r = self.s, self.red, self.pr, self.r
        n, m, k = s.n, s.m, len(s.actuator_states)
        exprs = (_flat(red.mass_matrix) + list(red.forcing)
                 + _flat(self.kin.dependent_velocity_matrix) + list(red.actuator_rates))
        body, it = self.cse(exprs)
        lines = self.head("redundant_rhs", [("_M", (n, n)), ("_f", (n, 1))], self.pos)
        lines += body + self.store("_M", n, n, it) + self.store("_f", n, 1, it)
        Bexpr = [[next(it) for _ in range(n)] for _ in range(m)]
        rates = [next(it) for _ in range(k)]
        lines.append(f"{r.ind}_solve_cols(_M, _f, {n}, 1)")
        for j, q in enumerate(s.independent):
            lines.append(f"{r.ind}{r.row('_out', self.pos[q])} = {pr.doprint(s.velocities[q])}")
            lines.append(f"{r.ind}{r.row('_out', self.pos[s.velocities[q]])} = {r.a('_f', j, 0)}")
        for sig, q in enumerate(s.dependent):
            terms = " + ".join(f"({Bexpr[sig][j]}) * {pr.doprint(v)}"
                               for j, v in enumerate(s.independent_velocities))
            lines.append(f"{r.ind}{r.row('_out', self.pos[q])} = {terms}")
        for j, x in enumerate(s.actuator_states):
            lines.append(f"{r.ind}{r.row('_out', self.pos[x])} = {rates[j]}")
        return lines + self.tail()

    def _projected(self):
        """Shulgin's form through S^T (M qdd - h) = 0, S = [I; B], B solved per row
        (see ConstrainedSystem.shulgin): the same equations as the symbolic path."""
        s, mul, pr, r = self.s, self.mul, self.pr, self.r
        n, m, k = s.n, s.m, len(s.actuator_states)
        nm = n + m
        allocs = [("_Fq", (m, nm)), ("_Fd", (m, m)), ("_B", (m, n)), ("_col", (m, 1)),
                  ("_M", (nm, nm)), ("_h", (nm,)), ("_gam", (m,)), ("_c", (nm,)),
                  ("_Ms", (n, n)), ("_f", (n, 1)), ("_S", (nm, n), True)]
        lines = self.head("redundant_rhs", allocs, self.pos)
        body, it = self.cse(_flat(self.kin.constraint_jacobian))
        lines += body + self.store("_Fq", m, nm, it)
        lines += self.loops(f"""
# B = -F_qd^-1 F_qi, all columns in one elimination
for _r in range({m}):
    for _j in range({n}):
        A(_B, _r, _j) = -A(_Fq, _r, _j)
    for _s in range({m}):
        A(_Fd, _r, _s) = A(_Fq, _r, {n} + _s)
_solve_cols(_Fd, _B, {m}, {n})
""")
        vel_i = [pr.doprint(v) for v in s.independent_velocities]
        for sig, v in enumerate(s.dependent_velocities):
            terms = " + ".join(f"{r.a('_B', sig, j)} * {vel_i[j]}" for j in range(n))
            lines.append(f"{r.ind}{pr.doprint(v)} = {terms}")
        exprs = (_flat(mul.mass_matrix) + list(mul.forcing) + list(mul.constraint_bias)
                 + list(mul.actuator_rates))
        body, it = self.cse(exprs)
        lines += body
        lines += (self.store("_M", nm, nm, it) + self.store("_h", nm, None, it)
                  + self.store("_gam", m, None, it))
        rates = [next(it) for _ in range(k)]
        lines += self.loops(f"""
# c = [0; F_qd^-1 gamma], qdd = S qdd_i - c
for _r in range({m}):
    A(_col, _r, 0) = A(_gam, _r)
    for _s in range({m}):
        A(_Fd, _r, _s) = A(_Fq, _r, {n} + _s)
_solve_cols(_Fd, _col, {m}, 1)
for _j in range({n}):
    A(_c, _j) = 0.0
    A(_S, _j, _j) = 1.0
for _r in range({m}):
    A(_c, {n} + _r) = A(_col, _r, 0)
    for _j in range({n}):
        A(_S, {n} + _r, _j) = A(_B, _r, _j)
# M* = S^T M S, f* = S^T (h + M c)
for _a in range({nm}):
    _acc = COPY(A(_h, _a))
    for _e in range({nm}):
        _acc = _acc + A(_M, _a, _e) * A(_c, _e)
    A(_h, _a) = _acc
for _i in range({n}):
    _acc = 0.0
    for _a in range({nm}):
        _acc = _acc + A(_S, _a, _i) * A(_h, _a)
    A(_f, _i, 0) = _acc
    for _j in range({n}):
        _acc2 = 0.0
        for _a in range({nm}):
            _row = 0.0
            for _e in range({nm}):
                _row = _row + A(_M, _a, _e) * A(_S, _e, _j)
            _acc2 = _acc2 + A(_S, _a, _i) * _row
        A(_Ms, _i, _j) = _acc2
_solve_cols(_Ms, _f, {n}, 1)
""")
        for j, q in enumerate(s.independent):
            lines.append(f"{r.ind}{r.row('_out', self.pos[q])} = {pr.doprint(s.velocities[q])}")
            lines.append(f"{r.ind}{r.row('_out', self.pos[s.velocities[q]])} = {r.a('_f', j, 0)}")
        for sig, q in enumerate(s.dependent):
            lines.append(f"{r.ind}{r.row('_out', self.pos[q])} = "
                         f"{pr.doprint(s.dependent_velocities[sig])}")
        for j, x in enumerate(s.actuator_states):
            lines.append(f"{r.ind}{r.row('_out', self.pos[x])} = {rates[j]}")
        return lines + self.tail()

    # -- the multiplier form (Lyapunov's elimination) ------------------------------
    def multipliers(self):
        s, mul, pr, r = self.s, self.mul, self.pr, self.r
        n, m, k = s.n, s.m, len(s.actuator_states)
        nm = n + m
        exprs = (_flat(mul.mass_matrix) + list(mul.forcing)
                 + _flat(self.kin.constraint_jacobian) + list(mul.constraint_bias)
                 + list(mul.actuator_rates))
        allocs = [("_M", (nm, nm)), ("_h", (nm,)), ("_Fq", (m, nm)), ("_gam", (m,)),
                  ("_R", (nm, m + 1)), ("_col", (nm,)), ("_S", (m, m)), ("_lam", (m, 1))]
        lines = self.head("multiplier_rhs", allocs, self.mpos)
        body, it = self.cse(exprs)
        lines += body
        lines += (self.store("_M", nm, nm, it) + self.store("_h", nm, None, it)
                  + self.store("_Fq", m, nm, it) + self.store("_gam", m, None, it))
        rates = [next(it) for _ in range(k)]
        lines += self.loops(f"""
# 1. M^-1 h and M^-1 Fq^T: R = M^-1 [h, Fq^T], one elimination
for _j in range({nm}):
    A(_R, _j, 0) = A(_h, _j)
    for _s in range({m}):
        A(_R, _j, 1 + _s) = A(_Fq, _s, _j)
_solve_cols(_M, _R, {nm}, {m + 1})
# 2-4. Fq qdd + gamma = 0 solved for lambda
for _i in range({m}):
    _acc = -A(_gam, _i)
    for _j in range({nm}):
        _acc = _acc - A(_Fq, _i, _j) * A(_R, _j, 0)
    A(_lam, _i, 0) = _acc
    for _s in range({m}):
        _acc2 = 0.0
        for _j in range({nm}):
            _acc2 = _acc2 + A(_Fq, _i, _j) * A(_R, _j, 1 + _s)
        A(_S, _i, _s) = _acc2
_solve_cols(_S, _lam, {m}, 1)
# 5. accelerations
for _j in range({nm}):
    _acc = COPY(A(_R, _j, 0))
    for _s in range({m}):
        _acc = _acc + A(_R, _j, 1 + _s) * A(_lam, _s, 0)
    A(_col, _j) = _acc
""")
        for j, q in enumerate(s.coordinates):
            lines.append(f"{r.ind}{r.row('_out', self.mpos[q])} = {pr.doprint(s.velocities[q])}")
            lines.append(f"{r.ind}{r.row('_out', self.mpos[s.velocities[q]])} = {r.a('_col', j)}")
        for j, x in enumerate(s.actuator_states):
            lines.append(f"{r.ind}{r.row('_out', self.mpos[x])} = {rates[j]}")
        return lines + self.tail()


def _expand(line: str, r: _Render) -> str:
    """A(name, i, j) -> r.a(name, i, j); COPY(x) -> r.copy(x) (one per line)."""
    line = re.sub(r"\bA\((\w+), ([^()]*?)\)", lambda mo: r.a(mo.group(1), mo.group(2)), line)
    return re.sub(r"COPY\((.*)\)$", lambda mo: r.copy(mo.group(1)), line)


# Gaussian elimination with partial pivoting, in place, for nn x nn systems (nn small),
# on the nc columns of X (nn x nc) at once (a single right-hand side is a one-column X).
# The pivot is the first row of largest |A[r, c]| from the diagonal down (a NaN never
# wins).
_SOLVE_SCALAR = """
@njit(cache=True, error_model="numpy")
def _solve_cols(A, X, nn, nc):
    for c in range(nn):
        piv = c
        for r in range(c + 1, nn):
            if abs(A[r, c]) > abs(A[piv, c]):
                piv = r
        if piv != c:
            for j in range(nn):
                A[c, j], A[piv, j] = A[piv, j], A[c, j]
            for k in range(nc):
                X[c, k], X[piv, k] = X[piv, k], X[c, k]
        for r in range(c + 1, nn):
            f = A[r, c] / A[c, c]
            for j in range(c, nn):
                A[r, j] = A[r, j] - f * A[c, j]
            for k in range(nc):
                X[r, k] = X[r, k] - f * X[c, k]
    for c in range(nn - 1, -1, -1):
        for k in range(nc):
            acc = X[c, k]
            for j in range(c + 1, nn):
                acc = acc - A[c, j] * X[j, k]
            X[c, k] = acc / A[c, c]


@njit(cache=True, error_model="numpy")
def _ipow(x, n):
    r = x
    for _ in range(n - 1):
        r = r * x
    return r

""" + SCALAR_SOURCE

# The same elimination on a batch (A: batch x nn x nn, X: batch x nn x nc): every row of
# the batch pivots on its own, with the same comparisons and operations as above.
_SOLVE_NUMPY = """
def _solve_cols(A, X, nn, nc):
    rows = np.arange(A.shape[0])
    for c in range(nn):
        piv = np.full(A.shape[0], c)
        best = np.abs(A[:, c, c])
        for r in range(c + 1, nn):
            cand = np.abs(A[:, r, c])
            take = cand > best
            piv[take] = r
            best = np.where(take, cand, best)
        swap = piv != c
        if swap.any():
            i, k = rows[swap], piv[swap]
            top, other = A[i, c, :].copy(), A[i, k, :].copy()
            A[i, c, :], A[i, k, :] = other, top
            top, other = X[i, c, :].copy(), X[i, k, :].copy()
            X[i, c, :], X[i, k, :] = other, top
        for r in range(c + 1, nn):
            f = (A[:, r, c] / A[:, c, c])[:, None]
            A[:, r, c:nn] = A[:, r, c:nn] - f * A[:, c, c:nn]
            X[:, r, :] = X[:, r, :] - f * X[:, c, :]
    for c in range(nn - 1, -1, -1):
        acc = X[:, c, :].copy()
        for j in range(c + 1, nn):
            acc = acc - A[:, c, j, None] * X[:, j, :]
        X[:, c, :] = acc / A[:, c, c, None]


def _ipow(x, n):
    r = x
    for _ in range(n - 1):
        r = r * x
    return r

""" + NUMPY_SOURCE

_NAMES = ("sin, cos, tan, sqrt, exp, log = {m}.sin, {m}.cos, {m}.tan, {m}.sqrt, {m}.exp, {m}.log\n"
          "arcsin, arccos, arctan, arctan2 = {m}.{asin}, {m}.{acos}, {m}.{atan}, {m}.{atan2}\n")


_SEPARATOR = "\n# ---- numpy rendering ----\n"


# cmath has no atan2: its value from the real parts' quadrant, its first-order
# imaginary part the derivative of atan(y/x), all a complex step needs.
_ATAN2_COMPLEX = """
@njit(cache=True, error_model="numpy")
def _atan2(y, x):
    return complex(math.atan2(y.real, x.real),
                   (x.real * y.imag - y.real * x.imag) / (x.real * x.real + y.real * y.real))
"""


def complex_rendering(system, state_order) -> str:
    """The numba rendering on complex128 states, inputs and parameters (cmath's
    functions, complex work arrays): the same program, for complex-step derivatives
    (:mod:`reduced_model.sensitivity`). Cached as its own code-cache entry."""
    key = (f"rhs-program-complex:{PROGRAM_VERSION}:sympy {sp.__version__}:"
           f"{system.fingerprint()}:{[str(sym) for sym in state_order]}")

    def build():
        prog = _Program(system, state_order)
        prog.r = _Render(scalar=True, complex_=True)
        head = ["import cmath", "import math", "import numpy as np", "from numba import njit",
                "", _ATAN2_COMPLEX,
                _NAMES.format(m="cmath", asin="asin", acos="acos", atan="atan",
                              atan2="atan2").replace("cmath.atan2", "_atan2"),
                _SOLVE_SCALAR]
        return "\n".join(head + prog.redundant() + [""] + prog.multipliers() + [""])
    return codegen.cached_module(key, build)


def _renderings(system, state_order) -> tuple[str, str]:
    prog = _Program(system, state_order)
    out = []
    for scalar in (True, False):
        prog.r = _Render(scalar=scalar)
        if scalar:
            head = ["import math", "import numpy as np", "from numba import njit", "",
                    _NAMES.format(m="math", asin="asin", acos="acos", atan="atan",
                                  atan2="atan2"), _SOLVE_SCALAR]
        else:
            head = ["import numpy as np", "",
                    _NAMES.format(m="np", asin="arcsin", acos="arccos", atan="arctan",
                                  atan2="arctan2"), _SOLVE_NUMPY]
        out.append("\n".join(head + prog.redundant() + [""] + prog.multipliers() + [""]))
    return out[0], out[1]


def renderings(system, state_order) -> tuple[str, str]:
    """(numba rendering, NumPy rendering) of the system's right-hand sides, as module
    sources, from one derivation and one CSE, cached together (one code-cache entry
    keyed by the program's version, sympy's, the system and the state order), so the
    two can never come from different derivations.

    numba: ``redundant_rhs(z, u, p, out)``, ``multiplier_rhs(z, u, p, out)``, one row
    at a time. NumPy: ``redundant_rhs(z, u, p)``, ``multiplier_rhs(z, u, p)`` returning
    new batch arrays."""
    key = (f"rhs-program:{PROGRAM_VERSION}:sympy {sp.__version__}:{system.fingerprint()}:"
           f"{[str(sym) for sym in state_order]}")
    text = codegen.cached_module(key, lambda: _SEPARATOR.join(_renderings(system, state_order)))
    kernel, numpy_ = text.split(_SEPARATOR)
    return kernel, numpy_


#: Names the generated functions use for their own variables and helpers.
_RESERVED = {"np", "math", "njit", "sin", "cos", "tan", "sqrt", "exp", "log", "arcsin", "arccos",
             "arctan", "arctan2", "abs"}


def _check_names(system) -> None:
    """Every symbol of the system becomes a local name of the generated code: none may
    start with an underscore (the generated names do) or shadow a function it calls."""
    symbols = (system.coordinates + system.all_velocities + tuple(system.actuator_states)
               + tuple(system.inputs) + tuple(system.parameters))
    for sym in symbols:
        name = str(sym)
        if name.startswith("_") or name in _RESERVED:
            raise ValueError(f"{system.name}: symbol {name!r} cannot be a name in the generated "
                             "code (it starts with '_' or is one of "
                             f"{', '.join(sorted(_RESERVED))}); rename it")
