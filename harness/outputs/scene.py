"""What the logs draw of any mechanism: its MJCF's geoms, placed by MuJoCo's own kinematics.

For every sample of every model's trajectory the reported state goes into ``qpos``
through the declaration's mapping (:func:`harness.plant.mujoco_state`: the state
table's joints, or the mechanism's own mapping for joints the engine does not have),
``mj_kinematics`` places every body, and the geoms of the MJCF are the shapes. So a
new mechanism needs no drawing code: what MuJoCo's viewer shows is what Foxglove and
rerun show, for the reduced models too. The fixed geoms of the world body (but
planes) are the frame.

The view: the mechanisms here move in a plane; when every hinge axis is parallel,
the eye looks along that axis (from its positive side), with "up" against gravity.
"""

from __future__ import annotations

from functools import cached_property

import mujoco
import numpy as np

from ..mechanisms.base import Mechanism
from ..plant import mujoco_model, mujoco_state

__all__ = ["Scene", "GEOM_KINDS", "xyzw", "rotate"]

GEOM_KINDS = {int(mujoco.mjtGeom.mjGEOM_BOX): "box", int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere",
              int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsule",
              int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder",
              int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): "ellipsoid"}


def xyzw(wxyz: np.ndarray) -> np.ndarray:
    return np.concatenate([wxyz[..., 1:], wxyz[..., :1]], axis=-1)


def rotate(wxyz, v) -> np.ndarray:
    """`v` turned by the unit quaternion `wxyz` (MuJoCo's order)."""
    out = np.zeros(3)
    mujoco.mju_rotVecQuat(out, np.asarray(v, dtype=float), np.asarray(wxyz, dtype=float))
    return out


def _half_extents(kind: str, size: np.ndarray) -> np.ndarray:
    """Half-widths of a geom's box along its own x, y, z (MuJoCo's ``geom_size``: a
    capsule's and a cylinder's axis is z, of half-length size[1], radius size[0])."""
    size = np.asarray(size, dtype=float)
    if kind == "sphere":
        return np.full(3, size[0])
    if kind == "capsule":
        return np.array([size[0], size[0], size[1] + size[0]])
    if kind == "cylinder":
        return np.array([size[0], size[0], size[1]])
    return size[:3].copy()                     # box, ellipsoid


class Scene:
    """Body poses of a mechanism's MJCF for reported trajectories, and its geoms."""

    def __init__(self, mechanism: Mechanism, params):
        self.mechanism = mechanism
        self.params = params
        self.model = mujoco_model(mechanism, params, mechanism.default_plant)
        self.data = mujoco.MjData(self.model)
        self.bodies = [self.model.body(b).name or f"body{b}" for b in range(1, self.model.nbody)]

    def poses(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions (nsample x nbody x 3) and quaternions (x, y, z, w) of every moving
        or fixed body but the world, for reported states z (nsample x states)."""
        z = np.atleast_2d(z)
        n = z.shape[0]
        pos = np.full((n, len(self.bodies), 3), np.nan)
        quat = np.tile([0.0, 0.0, 0.0, 1.0], (n, len(self.bodies), 1))
        ok = np.all(np.isfinite(z), axis=1)
        if ok.any():
            qpos, _, _ = mujoco_state(self.mechanism, self.params, self.model, z[ok])
            for row, k in enumerate(np.flatnonzero(ok)):
                self.data.qpos[:] = qpos[row]
                mujoco.mj_kinematics(self.model, self.data)
                pos[k] = self.data.xpos[1:]
                quat[k] = xyzw(self.data.xquat[1:])
        return pos, quat

    @cached_property
    def geoms(self) -> list[dict]:
        """The drawable geoms: body index (0-based among the bodies but the world; -1 for
        the world's own), kind, centre and orientation (wxyz) in the body frame, size."""
        out = []
        m = self.model
        for g in range(m.ngeom):
            kind = GEOM_KINDS.get(int(m.geom_type[g]))
            if kind is None:
                continue
            out.append({"body": int(m.geom_bodyid[g]) - 1, "kind": kind,
                        "pos": m.geom_pos[g].copy(), "quat": m.geom_quat[g].copy(),
                        "size": m.geom_size[g].copy(), "name": m.geom(g).name or f"geom{g}",
                        "rgba": m.geom_rgba[g].copy()})
        return out

    @property
    def moving_geoms(self) -> list[dict]:
        return [g for g in self.geoms if g["body"] >= 0]

    @property
    def frame_geoms(self) -> list[dict]:
        return [g for g in self.geoms if g["body"] < 0]

    @cached_property
    def axis(self) -> np.ndarray | None:
        """The common world axis of every hinge at qpos0 (None when they differ)."""
        m = self.model
        d = mujoco.MjData(m)
        mujoco.mj_kinematics(m, d)
        axes = [d.xaxis[j] for j in range(m.njnt)
                if int(m.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_HINGE)]
        if not axes:
            return None
        first = axes[0] / np.linalg.norm(axes[0])
        if all(abs(abs(np.dot(a / np.linalg.norm(a), first)) - 1) < 1e-9 for a in axes):
            return first
        return None

    @property
    def up(self) -> np.ndarray:
        """"Up" in the view: against gravity, in the plane of motion (else the plane's
        second axis)."""
        g = -np.asarray(self.model.opt.gravity, dtype=float)
        n = self.axis
        if n is not None:
            g = g - np.dot(g, n) * n
        if np.linalg.norm(g) < 1e-12:
            if n is None:
                return np.array([0.0, 0.0, 1.0])
            helper = np.array([0.0, 1.0, 0.0]) if abs(n[1]) < 0.9 else np.array([0.0, 0.0, 1.0])
            g = helper - np.dot(helper, n) * n
        return g / np.linalg.norm(g)

    def extent(self, pos: np.ndarray, quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) corners of the world box holding every geom at poses (.. x nbody)
        and the frame's geoms: the corners of each geom's own box (its half-extents along
        its axes, :func:`_half_extents`), turned into the world."""
        pts = []
        flat_p = pos.reshape(-1, len(self.bodies), 3)
        flat_q = quat.reshape(-1, len(self.bodies), 4)
        for g in self.geoms:
            h = _half_extents(g["kind"], g["size"])
            local = np.array([[sx * h[0], sy * h[1], sz * h[2]] for sx in (-1, 1)
                              for sy in (-1, 1) for sz in (-1, 1)])
            in_body = np.array([rotate(g["quat"], c) for c in local]) + g["pos"]
            if g["body"] < 0:
                pts.append(in_body)
                continue
            for k in range(flat_p.shape[0]):
                if not np.all(np.isfinite(flat_p[k, g["body"]])):
                    continue
                x, y, z, w = flat_q[k, g["body"]]
                pts.append(np.array([rotate([w, x, y, z], c) for c in in_body])
                           + flat_p[k, g["body"]])
        if not pts:
            return np.zeros(3), np.zeros(3)
        pts = np.concatenate(pts)
        return pts.min(axis=0), pts.max(axis=0)

    def spacing(self, pos: np.ndarray, quat: np.ndarray) -> float:
        """Distance between the models of a case when they stand side by side: 0.3 of
        the mechanism's extent (at least 2 cm)."""
        lo, hi = self.extent(pos, quat)
        return max(0.3 * float(np.max(hi - lo)), 0.02)
