"""The pieces the two renderings of reduced_model.rhs_program share, on their own.

* The printer: integer and half-integer powers become multiplication chains and
  square roots; every printed expression must still be the expression (against
  sympy.lambdify at random points), including reciprocals of sums, which a chain
  without parentheses would turn into 1.0/a + b.
* The elimination: the numba `_solve_cols` (one row at a time) and the NumPy one
  (a whole batch, each row pivoting on its own) on batches that need row swaps,
  hold ties in the pivot column and carry a NaN row: bit for bit, and against
  LAPACK's solve at round-off.
"""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from reduced_model import rhs_program as rp

a, b, x, y = sp.symbols("a b x y", positive=True)
EXPRESSIONS = [
    x / (a + b), (a + b) ** -2, (a + b) ** sp.Rational(-3, 2), (a + b) ** 3, x**5, 1 / (x * y),
    sp.sqrt(a + b), (a + b) ** sp.Rational(3, 2), x**-3 * (a - b), -(a + b) ** -1,
    sp.sin(x) ** 2 / (1 + sp.cos(y)), (x - y) ** 4,
]


def _namespace():
    ns = {"np": np}
    exec(rp._SOLVE_NUMPY, ns)                      # _ipow
    ns.update(sin=np.sin, cos=np.cos, sqrt=np.sqrt)
    return ns


@pytest.mark.parametrize("expr", EXPRESSIONS, ids=[str(e) for e in EXPRESSIONS])
def test_printed_expression_is_the_expression(expr):
    text = rp._Printer().doprint(expr)
    assert "**" not in text or expr.free_symbols == set(), text     # no pow left
    rng = np.random.default_rng(3)
    vals = {s: rng.uniform(0.3, 2.0, 50) for s in (a, b, x, y)}
    got = eval(text, _namespace(), {str(s): v for s, v in vals.items()})
    want = sp.lambdify((a, b, x, y), expr, "numpy")(*vals.values())
    # Chains and pow round differently: a few ulp of the value (at most 16 roundings).
    np.testing.assert_allclose(got, want, rtol=1e-14, atol=0)


def test_cse_of_a_shared_reciprocal_of_a_sum():
    reps, reduced = sp.cse([x / (a + b), y / (a + b)], symbols=sp.numbered_symbols("_c"),
                           optimizations="basic")
    pr = rp._Printer()
    ns, loc = _namespace(), {"a": 0.7, "b": 1.9, "x": 1.3, "y": 0.4}
    for s, e in reps:
        loc[str(s)] = eval(pr.doprint(e), ns, loc)
    got = [eval(pr.doprint(e), ns, loc) for e in reduced]
    assert got == pytest.approx([1.3 / 2.6, 0.4 / 2.6], rel=1e-15)


def _scalar_solver():
    numba = pytest.importorskip("numba")
    ns = {"np": np, "njit": numba.njit}
    exec(rp._SOLVE_SCALAR.replace("cache=True", "cache=False"), ns)
    return ns["_solve_cols"]


@pytest.mark.parametrize("nc", [1, 3])        # one right-hand side (a 1-column X), several
def test_numba_and_numpy_elimination_agree_bit_for_bit(nc):
    solve_row = _scalar_solver()
    ns = _namespace()
    rng = np.random.default_rng(17)
    nb, nn = 400, 7
    A = rng.normal(size=(nb, nn, nn)) + 3 * np.eye(nn) * rng.uniform(0, 1, (nb, 1, 1))
    A[::7, :, 0] = A[::7, :1, 0]                  # ties in the first pivot column
    A[::11, 0, 0] = 0.0                           # a zero on the diagonal: must swap
    A[5, 2, 3] = np.nan                           # a NaN row
    X = rng.normal(size=(nb, nn, nc))
    An, Xn = A.copy(), X.copy()
    ns["_solve_cols"](An, Xn, nn, nc)
    Xs = X.copy()
    for k in range(nb):
        As = A[k].copy()
        solve_row(As, Xs[k], nn, nc)
    assert np.array_equal(Xn, Xs, equal_nan=True)
    assert np.isnan(Xn[5]).any() and np.isfinite(np.delete(Xn, 5, axis=0)).all()
    # Row swaps happened (the zero diagonal forces one), and the answer is the answer:
    # LAPACK's LU solves the same systems; on these well-conditioned matrices (|A^-1|
    # |A| moderate) both are within a few hundred ulp of each other.
    ok = np.ones(nb, dtype=bool)
    ok[5] = False
    ref = np.linalg.solve(A[ok], X[ok])
    assert np.abs(Xn[ok] - ref).max() <= 1e-12 * np.abs(ref).max()

