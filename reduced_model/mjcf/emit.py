"""Trigonometric polynomials written as sympy expressions in the coordinates."""

from __future__ import annotations

import cmath

import sympy as sp

from .coordinates import Coordinates
from .symbols import ParameterTable
from .trigpoly import PRUNE, TrigPoly, digits


class Emitter:
    """Writes polynomials as sympy expressions in the coordinates, every coefficient a
    parameter; hinge terms as cos/sin of integer combinations of the coordinates (the
    reference angles qpos0 folded into the coefficients' phases)."""

    def __init__(self, coords: Coordinates, params: ParameterTable):
        self.params = params
        self.hinges = coords.hinges
        self.slides = coords.slides
        self._trig: dict[int, tuple] = {}
        self._mono: dict[int, sp.Expr] = {}
        self._slide_dev: list[sp.Expr] = []
        for c in self.slides:
            if c.qpos0 == 0.0:
                self._slide_dev.append(c.symbol)
            else:
                self._slide_dev.append(c.symbol - params.named(f"qpos0_{c.name}", c.qpos0,
                                                               f"qpos0 of joint {c.name!r}"))

    def _trig_of(self, hkey: int):
        t = self._trig.get(hkey)
        if t is None:
            ds = digits(hkey, len(self.hinges))
            angle = sp.Add(*[d * c.symbol for d, c in zip(ds, self.hinges) if d])
            phase = sum(d * c.qpos0 for d, c in zip(ds, self.hinges) if d)
            t = (sp.cos(angle), sp.sin(angle), phase)
            self._trig[hkey] = t
        return t

    def _monomial(self, ekey: int) -> sp.Expr:
        mono = self._mono.get(ekey)
        if mono is None:
            exps = digits(ekey, len(self.slides)) if self.slides else []
            mono = sp.Mul(*[dev**e for dev, e in zip(self._slide_dev, exps) if e])
            self._mono[ekey] = mono
        return mono

    def emit(self, a: TrigPoly) -> sp.Expr:
        terms = []
        P = self.params.derived
        for (h, e), (c, m) in a.terms.items():
            if h < 0:
                continue
            thr = PRUNE * m
            mono = self._monomial(e) if e else sp.Integer(1)
            if h == 0:
                if abs(c.real) > thr:
                    terms.append(P(c.real) * mono)
                continue
            cosx, sinx, phase = self._trig_of(h)
            if phase:
                c = c * cmath.exp(-1j * phase)
            re, im = 2.0 * c.real, 2.0 * c.imag
            if abs(re) > 2 * thr:
                terms.append(P(re) * cosx * mono)
            if abs(im) > 2 * thr:
                terms.append(-P(im) * sinx * mono)
        return sp.Add(*terms)
