"""Trigonometric polynomials in the joint coordinates.

A real function of the coordinates as sum_k c_k exp(i n_k . phi) prod_s s^e_k, phi the
hinges' deviations qpos - qpos0, s the slides'. A term's key is (hinge key, slide key):
the hinge key packs the integer frequencies n (balanced digits in base :data:`BASE`),
the slide key the exponents e; multiplying terms adds keys. Each term keeps its complex
coefficient and its "absolute mass" (the sum of the magnitudes of the products that made
it): a coefficient at or below :data:`PRUNE` times its mass is a cancellation at
round-off (e.g. the cross terms of two rotations about one axis, cos a cos b - sin a
sin b = cos(a + b)) and is dropped. Conjugate terms (n, -n) are both kept; expressions
are emitted from the half with a positive hinge key (:class:`~.emit.Emitter`).
"""

from __future__ import annotations

import numpy as np

#: Digit base of the keys: a hinge's frequency and a slide's exponent in a term stay within
#: +-(BASE/2 - 1) (they reach 2 in the mass matrix, the tendons' squared lengths and the
#: weld's relative rotation); the number of coordinates is unbounded (Python integers).
BASE = 64
#: Relative size below which a coefficient is a cancellation at round-off: the
#: coefficients come from at most a few hundred floating-point operations on the model's
#: numbers, whose accumulated rounding stays below ~1e-13 of the terms' magnitudes; a
#: true coefficient 1e-12 of its terms' magnitudes is beyond what the model's own
#: numbers (given to 6-17 digits) resolve.
PRUNE = 1e-12


def digits(key: int, count: int) -> list[int]:
    """The `count` balanced base-:data:`BASE` digits of `key`, lowest first."""
    out = []
    for _ in range(count):
        d = key % BASE
        if d >= BASE // 2:
            d -= BASE
        out.append(d)
        key = (key - d) // BASE
    return out


def _add_term(terms: dict, key, c, m) -> None:
    """terms[key] += [c, m] (a new term when there is none)."""
    e = terms.get(key)
    if e is None:
        terms[key] = [c, m]
    else:
        e[0] += c
        e[1] += m


class TrigPoly:
    """A trigonometric polynomial: ``terms`` maps a key (hinge key, slide key) to its
    [complex coefficient, absolute mass] (see the module docstring).

    ``+`` and ``-`` and :meth:`combination` return new, pruned polynomials;
    :meth:`accumulate` and :meth:`accumulate_product` add into this one in place and
    leave the pruning to the caller, so that a sum of many products is pruned once, at
    its end.
    """

    __slots__ = ("terms",)

    def __init__(self, terms: dict | None = None):
        self.terms = {} if terms is None else terms

    @classmethod
    def constant(cls, c) -> TrigPoly:
        c = complex(c)
        return cls({(0, 0): [c, abs(c)]} if c != 0 else {})

    @classmethod
    def combination(cls, pairs) -> TrigPoly:
        """sum s * a over the (number s, polynomial a) pairs, pruned."""
        out = cls()
        for s, a in pairs:
            out.accumulate(a, s)
        return out.prune()

    def __bool__(self) -> bool:
        return bool(self.terms)

    def __add__(self, other: TrigPoly) -> TrigPoly:
        return TrigPoly.combination([(1.0, self), (1.0, other)])

    def __sub__(self, other: TrigPoly) -> TrigPoly:
        return TrigPoly.combination([(1.0, self), (-1.0, other)])

    def prune(self) -> TrigPoly:
        """Drops, in place, the terms cancelled at round-off (see :data:`PRUNE`)."""
        dead = [k for k, (c, m) in self.terms.items() if c == 0 or abs(c) <= PRUNE * m]
        for k in dead:
            del self.terms[k]
        return self

    def accumulate(self, src: TrigPoly, scale=1.0) -> TrigPoly:
        """self += scale * src, scale a (possibly complex) number."""
        if scale == 0:
            return self
        sa = abs(scale)
        for k, (c, m) in src.terms.items():
            _add_term(self.terms, k, scale * c, sa * m)
        return self

    def accumulate_product(self, a: TrigPoly, b: TrigPoly, scale=1.0) -> TrigPoly:
        """self += scale * a * b."""
        if scale == 0 or not a or not b:
            return self
        sa = abs(scale)
        for (ha, ea), (ca, ma) in a.terms.items():
            sca = scale * ca
            sma = sa * ma
            for (hb, eb), (cb, mb) in b.terms.items():
                _add_term(self.terms, (ha + hb, ea + eb), sca * cb, sma * mb)
        return self

    def shifted(self, dh: int, de: int, scale=1.0) -> TrigPoly:
        """scale * self * exp(i dh-key) * slide-monomial(de-key)."""
        sa = abs(scale)
        return TrigPoly({(h + dh, e + de): [scale * c, sa * m]
                         for (h, e), (c, m) in self.terms.items()})

    def evaluate(self, phi: np.ndarray, s: np.ndarray) -> np.ndarray:
        """Value at hinge deviations `phi` (batch x hinges) and slide deviations `s`
        (batch x slides)."""
        nh, ns = phi.shape[1], s.shape[1]
        out = np.zeros(phi.shape[0], dtype=complex)
        for (h, e), (c, m) in self.terms.items():
            term = np.full(phi.shape[0], c, dtype=complex)
            if h:
                n = np.array(digits(h, nh), dtype=float)
                term = term * np.exp(1j * (phi @ n))
            if e:
                for k, d in enumerate(digits(e, ns)):
                    if d:
                        term = term * s[:, k] ** d
            out += term
        return out.real

    def gradient(self, phi: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Derivatives with respect to the hinge deviations and the slide deviations at
        one point (`phi`: hinges, `s`: slides)."""
        nh, ns = len(phi), len(s)
        gh = np.zeros(nh, dtype=complex)
        gs = np.zeros(ns, dtype=complex)
        for (h, e), (c, m) in self.terms.items():
            n = np.array(digits(h, nh), dtype=float) if h else np.zeros(nh)
            ex = digits(e, ns) if e else [0] * ns
            base = c * (np.exp(1j * (phi @ n)) if h else 1.0)
            mono = np.prod([s[k] ** d for k, d in enumerate(ex)]) if ns else 1.0
            gh += 1j * n * base * mono
            for k, d in enumerate(ex):
                if d:
                    gs[k] += base * d * s[k] ** (d - 1) * np.prod(
                        [s[i] ** ex[i] for i in range(ns) if i != k])
        return gh.real, gs.real
