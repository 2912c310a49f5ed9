"""Kinematics: every body's world pose as trigonometric polynomials in the coordinates,
and the mass matrix assembled from each body's Jacobian in its own frame.

MuJoCo's convention followed, ``mj_kinematics`` (engine_core_smooth.c; doc
``overview.rst`` "Kinematic tree", ``XMLreference.rst`` joint/ref): a body's frame is
its parent's frame moved by ``body_pos`` and turned by ``body_quat``; then each of its
joints, in order: a hinge turns the frame by ``qpos - qpos0`` about ``jnt_axis`` (in
the frame as it is before that joint) through the anchor ``jnt_pos``; a slide moves it
by ``(qpos - qpos0) jnt_axis``. The inertial frame is ``body_ipos``/``body_iquat`` in
the body frame, sites ``site_pos``/``site_quat``.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from . import vectors as vec
from .coordinates import Coordinates
from .trigpoly import TrigPoly


class Kinematics:
    """World poses of every body (and the ingredients of the mass matrix) as
    polynomials, following mj_kinematics (see the module docstring).

    ``R[b]`` is the body's rotation as three row vectors, ``p[b]`` its position;
    ``axes[j]`` the world axis of coordinate j at its joint; ``rel[b]`` every ancestor
    joint's axis and anchor in body b's own frame (only the joints between enter).
    """

    def __init__(self, model, coords: Coordinates, bodies: Sequence[int]):
        self.coords = coords
        self.nh = len(coords.hinges)
        self.ns = len(coords.slides)
        nbody = model.nbody
        eye = np.eye(3)
        self.R: list = [None] * nbody
        self.p: list = [None] * nbody
        self.rel: list = [None] * nbody
        self.axes: dict[int, list] = {}
        self.R[0] = [vec.const(eye[i]) for i in range(3)]
        self.p[0] = vec.const(np.zeros(3))
        self.rel[0] = []
        included = set(bodies)
        for b in range(1, nbody):
            if b not in included:
                continue
            parent = int(model.body_parentid[b])
            C = vec.quat2mat(model.body_quat[b])
            bpos = np.array(model.body_pos[b], dtype=float)
            Rp, pp = self.R[parent], self.p[parent]
            p = vec.combination([(1.0, pp)] + [(bpos[k], [Rp[0][k], Rp[1][k], Rp[2][k]])
                                               for k in range(3) if bpos[k] != 0])
            R = [vec.mat_vec(C.T, row) for row in Rp]
            rel = [(k, kind, vec.mat_vec(C.T, u), None if r is None else
                    vec.mat_vec(C.T, vec.sub(r, vec.const(bpos))))
                   for (k, kind, u, r) in self.rel[parent]]
            first = int(model.body_jntadr[b])
            for j in range(first, first + int(model.body_jntnum[b])):
                idx = coords.position[j]
                c = coords[idx]
                axis = vec.snap(model.jnt_axis[j])
                jp = np.array(model.jnt_pos[j], dtype=float)
                world_axis = [vec.dot_const(axis, row) for row in R]
                self.axes[idx] = world_axis
                if c.kind == "hinge":
                    anchor = vec.add(p, [vec.dot_const(jp, row) for row in R])
                    R = [vec.rotate(row, axis, c.unit, -1.0) for row in R]
                    p = vec.sub(anchor, [vec.dot_const(jp, row) for row in R])
                    jpv = vec.const(jp)
                    rel = [(k, kind, vec.rotate(u, axis, c.unit, -1.0),
                            None if r is None else
                            vec.add(jpv, vec.rotate(vec.sub(r, jpv), axis, c.unit, -1.0)))
                           for (k, kind, u, r) in rel]
                    rel.append((idx, "hinge", vec.const(axis), vec.const(jp)))
                else:
                    p = vec.add(p, [a.shifted(0, c.unit) for a in world_axis])
                    step = [TrigPoly.constant(axis[i]).shifted(0, c.unit) for i in range(3)]
                    rel = [(k, kind, u, None if r is None else vec.sub(r, step))
                           for (k, kind, u, r) in rel]
                    rel.append((idx, "slide", vec.const(axis), None))
            self.R[b], self.p[b], self.rel[b] = R, p, rel

    # -- points and frames -------------------------------------------------------
    def point(self, body: int, local) -> list:
        """World position of a point fixed in `body` at `local`."""
        local = np.asarray(local, dtype=float)
        R = self.R[body]
        return vec.combination([(1.0, self.p[body])]
                               + [(local[k], [R[0][k], R[1][k], R[2][k]])
                                  for k in range(3) if local[k] != 0])

    def rotation(self, body: int, local_quat=None) -> list:
        """World rotation (rows) of `body`'s frame, times a fixed local rotation."""
        R = self.R[body]
        if local_quat is None:
            return R
        S = vec.quat2mat(local_quat)
        return [vec.mat_vec(S.T, row) for row in R]

    # -- the mass matrix ---------------------------------------------------------
    def mass_matrix(self, model, bodies: Sequence[int]) -> dict:
        """{(i, j): polynomial} for i <= j: sum over bodies of m Jv_i.Jv_j + Jw_i^T I
        Jw_j, each body's Jacobian taken in its own frame."""
        M: dict = {}
        for b in bodies:
            mass = float(model.body_mass[b])
            inertia = np.array(model.body_inertia[b], dtype=float)
            if mass == 0.0 and not inertia.any():
                continue
            c = np.array(model.body_ipos[b], dtype=float)
            Ri = vec.quat2mat(model.body_iquat[b])
            I_loc = Ri @ np.diag(inertia) @ Ri.T
            cv = vec.const(c)
            cols = []
            for (k, kind, u, r) in self.rel[b]:
                if kind == "hinge":
                    cols.append((k, vec.cross(u, vec.sub(cv, r)), u))
                else:
                    cols.append((k, u, None))
            for a in range(len(cols)):
                ka, jva, jwa = cols[a]
                Iw = vec.mat_vec(I_loc, jwa) if jwa is not None else None
                for bb in range(a, len(cols)):
                    kb, jvb, jwb = cols[bb]
                    key = (min(ka, kb), max(ka, kb))
                    acc = M.get(key)
                    if acc is None:
                        acc = M[key] = TrigPoly()
                    vec.accumulate_dot(acc, jva, jvb, mass)
                    if Iw is not None and jwb is not None:
                        vec.accumulate_dot(acc, Iw, jwb)
        return {k: v.prune() for k, v in M.items()}

    # -- numeric poses (for checks) ----------------------------------------------
    def body_poses(self, q: np.ndarray, coordinates) -> tuple[np.ndarray, np.ndarray]:
        order = {c.symbol: k for k, c in enumerate(coordinates)}
        phi = np.zeros((q.shape[0], self.nh))
        s = np.zeros((q.shape[0], self.ns))
        for c in self.coords:
            col = q[:, order[c.symbol]] - c.qpos0
            (phi if c.kind == "hinge" else s)[:, c.index] = col
        nb = len(self.R)
        pos = np.zeros((q.shape[0], nb, 3))
        mat = np.tile(np.eye(3), (q.shape[0], nb, 1, 1))
        for b in range(1, nb):
            if self.R[b] is None:
                continue
            for i in range(3):
                pos[:, b, i] = self.p[b][i].evaluate(phi, s)
                for j in range(3):
                    mat[:, b, i, j] = self.R[b][i][j].evaluate(phi, s)
        return pos, mat
