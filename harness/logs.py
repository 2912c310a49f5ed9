"""`run.mcap` and `run.rrd` of a generic validate run, for any mechanism with an MJCF.

The bodies' poses come from MuJoCo's own kinematics: for every sample of every
model's trajectory the coordinates go into ``qpos`` through the state table's
joint names (:attr:`StateVariable.joint`), ``mj_kinematics`` places every body,
and the geoms of the MJCF are the shapes. So a new mechanism needs no drawing
code: what MuJoCo's viewer shows is what Foxglove and rerun show, for the
reduced models too. (Joints that are not in the state table stay at ``qpos0``.)

Kept cases: the worst :data:`KEEP_WORST` per MuJoCo pair (largest discrepancy of
the first compared variable) and the typical case, in case order.

MCAP channels (standard Foxglove schemas): ``/tf`` (frames
``case<N>/<model>/<body>``), ``/scene`` (the geoms, locked to those frames, once
per case), ``/case<N>/<model>/signals`` (JSON: t, every coordinate and rate,
residual). Metadata: ``configuration``, ``case<N>`` (per-pair verdicts and
maxima), ``kept``, ``status``. rerun entities: ``/case<N>/mechanism/<model>/<body>``
(Transform3D over ``sim_time``, static shapes), ``/case<N>/series/<var>/<model>``,
``/case<N>/discrepancy/<var>/mujoco_vs_<model>``, ``/case<N>/residual/<model>``.
Models of one case stand side by side along x, one colour per model.
"""

from __future__ import annotations

import json
from functools import cached_property
from pathlib import Path

import mujoco
import numpy as np

from .log_encoding import model_color as _color
from .mechanisms import Mechanism

__all__ = ["KEEP_WORST", "kept_cases", "Kinematics", "KeptPoses", "write_mcap", "write_rrd"]

KEEP_WORST = 3
_GEOM_KINDS = {int(mujoco.mjtGeom.mjGEOM_BOX): "box", int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere",
               int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsule",
               int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder",
               int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): "ellipsoid"}


def kept_cases(result) -> dict[str, list[int]]:
    """group -> case ids: the worst few per MuJoCo pair, and the typical case."""
    first = next(iter(result.config.mechanism.compared))
    out = {}
    for key, pr in result.pairs.items():
        if key.startswith("mujoco~"):
            order = np.argsort(-pr.variables[first].max, kind="stable")
            out[f"worst {key}"] = [int(c) for c in order[:KEEP_WORST]]
    out["typical"] = [int(result.typical)]
    return out


def _xyzw(wxyz: np.ndarray) -> np.ndarray:
    return np.concatenate([wxyz[..., 1:], wxyz[..., :1]], axis=-1)


def _rotate(wxyz: np.ndarray, v: np.ndarray) -> np.ndarray:
    out = np.zeros(3)
    mujoco.mju_rotVecQuat(out, np.asarray(v, dtype=float), np.asarray(wxyz, dtype=float))
    return out


class Kinematics:
    """Body poses of a mechanism's MJCF for trajectories in the state table's columns."""

    def __init__(self, mechanism: Mechanism, params):
        m = mechanism
        self.model = m.build_model(params, m.dt, m.mujoco_integrator)
        self.data = mujoco.MjData(self.model)
        self.columns = [(int(self.model.joint(v.joint).qposadr[0]), m.column[v.name])
                        for v in m.coordinates if v.joint]
        self.bodies = [self.model.body(b).name or f"body{b}" for b in range(1, self.model.nbody)]

    def poses(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions (nsample x nbody x 3) and quaternions (x, y, z, w) of every body."""
        n = z.shape[0]
        pos = np.empty((n, len(self.bodies), 3))
        quat = np.empty((n, len(self.bodies), 4))
        for k in range(n):
            self.data.qpos[:] = self.model.qpos0
            for adr, col in self.columns:
                self.data.qpos[adr] = z[k, col]
            mujoco.mj_kinematics(self.model, self.data)
            pos[k] = self.data.xpos[1:]
            quat[k] = _xyzw(self.data.xquat[1:])
        return pos, quat

    @cached_property
    def geoms(self) -> list[dict]:
        """The drawable geoms: body index (0-based among moving and fixed bodies), kind,
        centre and orientation (wxyz) in the body frame, MuJoCo size."""
        out = []
        for g in range(self.model.ngeom):
            kind = _GEOM_KINDS.get(int(self.model.geom_type[g]))
            body = int(self.model.geom_bodyid[g])
            if kind is None or body == 0:
                continue
            out.append({"body": body - 1, "kind": kind, "pos": self.model.geom_pos[g].copy(),
                        "quat": self.model.geom_quat[g].copy(),
                        "size": self.model.geom_size[g].copy(),
                        "name": self.model.geom(g).name or f"geom{g}"})
        return out

    def spacing(self, z0: np.ndarray) -> float:
        """Distance along x between the models of a case: 1.3 times the mechanism's width."""
        pos, _ = self.poses(z0[None, :])
        xs = pos[0, :, 0]
        reach = max((float(np.max(g["size"][:2])) for g in self.geoms), default=0.0)
        return 1.3 * (float(np.ptp(xs)) + 2 * reach) or 0.1


class KeptPoses:
    """The kept cases' body poses, every model side by side along x, computed once for
    both logs: ``poses[(case, model)] = (positions, quaternions)``."""

    def __init__(self, result, kept: dict[str, list[int]]):
        self.kin = Kinematics(result.config.mechanism, result.config.params)
        self.cases = sorted({c for ids in kept.values() for c in ids})
        self.models = list(result.finest)
        dx = self.kin.spacing(result.initial[self.cases[0]]) if self.cases else 0.0
        self.poses = {}
        for case in self.cases:
            for j, model in enumerate(self.models):
                pos, quat = self.kin.poses(result.finest[model].z[case])
                pos[..., 0] += j * dx
                self.poses[(case, model)] = (pos, quat)


def _case_metrics(result, case: int) -> dict:
    return {key: {"verdict": str(pr.verdict[case]),
                  **{f"max_{v}": float(m.max[case]) for v, m in pr.variables.items()}}
            for key, pr in result.pairs.items()}


def write_mcap(result, path: Path, kept: dict[str, list[int]], poses: KeptPoses) -> None:
    import foxglove
    from foxglove import channels as fch
    from foxglove import messages as fm

    from .log_encoding import ns as _ns
    from .log_encoding import pose as _pose
    from .log_encoding import stamp as _stamp
    m = result.config.mechanism
    kin = poses.kin
    ctx = foxglove.Context()
    writer = foxglove.open_mcap(str(path), allow_overwrite=True, context=ctx)
    tf = fch.FrameTransformsChannel("/tf", context=ctx)
    scene = fch.SceneUpdateChannel("/scene", context=ctx)
    schema = {"type": "object", "properties": {k: {"type": "number"} for k in
                                               ("t", *m.state_names, "residual")}}
    writer.write_metadata("configuration", {"mechanism": m.name,
                                            "summary_keys": json.dumps(sorted(result.pairs))})
    models, cases = poses.models, poses.cases
    for case in cases:
        entities = []
        for model in models:
            rgb = [c / 255 for c in _color(model)]
            color = fm.Color(r=rgb[0], g=rgb[1], b=rgb[2], a=1.0 if model == "mujoco" else 0.8)
            for g in kin.geoms:
                s = g["size"]
                frame = f"case{case}/{model}/{kin.bodies[g['body']]}"
                pose = _pose(g["pos"], _xyzw(g["quat"]))
                prim = {}
                if g["kind"] == "box":
                    prim["cubes"] = [fm.CubePrimitive(pose=pose, color=color, size=fm.Vector3(
                        x=2 * s[0], y=2 * s[1], z=2 * s[2]))]
                elif g["kind"] in ("sphere", "ellipsoid"):
                    r = s if g["kind"] == "ellipsoid" else (s[0], s[0], s[0])
                    prim["spheres"] = [fm.SpherePrimitive(pose=pose, color=color, size=fm.Vector3(
                        x=2 * r[0], y=2 * r[1], z=2 * r[2]))]
                else:          # capsule / cylinder, axis along the geom's z
                    length = 2 * s[1] + (2 * s[0] if g["kind"] == "capsule" else 0.0)
                    prim["cylinders"] = [fm.CylinderPrimitive(
                        pose=pose, color=color, bottom_scale=1.0, top_scale=1.0,
                        size=fm.Vector3(x=2 * s[0], y=2 * s[0], z=length))]
                entities.append(fm.SceneEntity(timestamp=_stamp(0.0), frame_id=frame,
                                               id=f"{frame}/{g['name']}", frame_locked=True,
                                               **prim))
        scene.log(fm.SceneUpdate(entities=entities), log_time=0)
        for model in models:
            tr = result.finest[model]
            z = tr.z[case]
            pos, quat = poses.poses[(case, model)]
            signals = foxglove.Channel(
                f"/case{case}/{model}/signals", message_encoding="json", context=ctx,
                schema=foxglove.Schema(name=f"{m.name}.Signals", encoding="jsonschema",
                                       data=json.dumps(schema).encode()))
            for n, t in enumerate(tr.t):
                stamp, log_time = _stamp(t), _ns(t)
                tf.log(fm.FrameTransforms(transforms=[
                    fm.FrameTransform(timestamp=stamp, parent_frame_id="world",
                                      child_frame_id=f"case{case}/{model}/{body}",
                                      translation=fm.Vector3(x=float(pos[n, b, 0]),
                                                             y=float(pos[n, b, 1]),
                                                             z=float(pos[n, b, 2])),
                                      rotation=fm.Quaternion(x=float(quat[n, b, 0]),
                                                             y=float(quat[n, b, 1]),
                                                             z=float(quat[n, b, 2]),
                                                             w=float(quat[n, b, 3])))
                    for b, body in enumerate(kin.bodies)]), log_time=log_time)
                signals.log({"t": float(t), **{name: float(z[n, k])
                                               for k, name in enumerate(m.state_names)},
                             "residual": float(tr.residual[case, n])}, log_time=log_time)
        writer.write_metadata(f"case{case}", {k: json.dumps(v)
                                              for k, v in _case_metrics(result, case).items()})
    writer.write_metadata("kept", {k: json.dumps(v) for k, v in kept.items()})
    writer.write_metadata("status", {"status": "complete", "cases_written": json.dumps(cases)})
    writer.close()


def write_rrd(result, path: Path, poses: KeptPoses) -> None:
    import rerun as rr
    m = result.config.mechanism
    kin = poses.kin
    rec = rr.RecordingStream(f"{m.name}_harness")
    rec.save(str(path))
    for case in poses.cases:
        for model in poses.models:
            tr = result.finest[model]
            z = tr.z[case]
            pos, quat = poses.poses[(case, model)]
            index = [rr.TimeColumn("sim_time", duration=tr.t)]
            color = _color(model)
            for b, body in enumerate(kin.bodies):
                entity = f"/case{case}/mechanism/{model}/{body}"
                rr.send_columns(entity, indexes=index, recording=rec,
                                columns=rr.Transform3D.columns(translation=pos[:, b],
                                                               quaternion=quat[:, b]))
                for g in (g for g in kin.geoms if g["body"] == b):
                    rr.log(f"{entity}/{g['name']}", _rerun_shape(rr, g, color), static=True,
                           recording=rec)
            for k, name in enumerate(m.state_names):
                rr.send_columns(f"/case{case}/series/{name}/{model}", indexes=index,
                                columns=rr.Scalars.columns(scalars=z[:, k]), recording=rec)
                if model != "mujoco" and name in m.compared:
                    mj = result.finest["mujoco"].z[case]
                    rr.send_columns(f"/case{case}/discrepancy/{name}/mujoco_vs_{model}",
                                    indexes=index, recording=rec,
                                    columns=rr.Scalars.columns(scalars=np.abs(mj[:, k] - z[:, k])))
            rr.send_columns(f"/case{case}/residual/{model}", indexes=index, recording=rec,
                            columns=rr.Scalars.columns(scalars=np.abs(tr.residual[case])))
    rec.flush()
    rec.disconnect()


def _rerun_shape(rr, g: dict, color):
    s = g["size"]
    q = _xyzw(g["quat"])
    if g["kind"] == "box":
        return rr.Boxes3D(centers=[g["pos"]], half_sizes=[s[:3]], quaternions=[q], colors=[color])
    if g["kind"] in ("sphere", "ellipsoid"):
        half = s[:3] if g["kind"] == "ellipsoid" else [s[0]] * 3
        return rr.Ellipsoids3D(centers=[g["pos"]], half_sizes=[half], quaternions=[q],
                               colors=[color])
    # Capsule (or cylinder, drawn as a capsule): rerun's runs from the origin along +z.
    start = g["pos"] - _rotate(g["quat"], [0.0, 0.0, s[1]])
    return rr.Capsules3D(lengths=[2 * s[1]], radii=[s[0]], translations=[start],
                         quaternions=[q], colors=[color])
