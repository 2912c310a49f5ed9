"""`run.mcap` for Foxglove, written chunk by chunk while the sweep runs.

Channels (standard Foxglove schemas wherever one fits):

======================================  =========================  ==============================
topic                                   schema                     content
======================================  =========================  ==============================
``/tf``                                 foxglove.FrameTransforms   world poses of beam, ball,
                                                                   wheel, lever of every kept case
                                                                   and model, frame
                                                                   ``case<N>/<model>/<body>``
``/scene``                              foxglove.SceneUpdate       the stand's shapes, locked to
                                                                   those frames (once per case)
``/case<N>/<model>/joints``             foxglove.JointStates       r, theta, alpha with rates
``/case<N>/<model>/signals``            JSON (jsonschema)          t, r, r_dot, theta, theta_dot,
                                                                   i, alpha, e, residual
======================================  =========================  ==============================

Models of one case stand side by side along y (``MODEL_SPACING`` apart) in the
3D panel. Metadata records: ``configuration`` (the run's settings), one
``case<N>`` per kept case (its per-pair metrics), and at the end ``kept`` and
``status`` (complete or interrupted). Log times are simulation time.
"""

from __future__ import annotations

import json
from pathlib import Path

import foxglove
import numpy as np
from foxglove import channels as fch
from foxglove import messages as fm

from reduced_model.params import StandParameters

from .stand_poses import BODIES, body_poses, shapes
from .validate import COMPARED

MODEL_SPACING = 0.12   # m between the models of a case in the 3D panel
SIGNAL_SCHEMA = {
    "type": "object",
    "properties": {k: {"type": "number"} for k in
                   ("t", "r", "r_dot", "theta", "theta_dot", "i", "alpha", "e", "residual")},
}
_COLORS = {"mujoco": (0.85, 0.2, 0.2, 1.0), "redundant": (0.2, 0.45, 0.9, 0.8),
           "multipliers": (0.2, 0.75, 0.4, 0.8), "linearized": (0.9, 0.6, 0.1, 0.8)}


def _ns(t: float) -> int:
    return int(round(t * 1e9))


def _stamp(t: float) -> fm.Timestamp:
    ns = _ns(t)
    return fm.Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)


def _pose(pos, quat) -> fm.Pose:
    return fm.Pose(position=fm.Vector3(x=float(pos[0]), y=float(pos[1]), z=float(pos[2])),
                   orientation=fm.Quaternion(x=float(quat[0]), y=float(quat[1]),
                                             z=float(quat[2]), w=float(quat[3])))


class McapLog:
    """An MCAP file that grows one chunk of kept cases at a time."""

    def __init__(self, path: Path, params: StandParameters, models, configuration: dict):
        self.path = Path(path)
        self.params = params
        self.models = list(models)
        self.context = foxglove.Context()
        self.writer = foxglove.open_mcap(str(self.path), allow_overwrite=True, context=self.context)
        self.tf = fch.FrameTransformsChannel("/tf", context=self.context)
        self.scene = fch.SceneUpdateChannel("/scene", context=self.context)
        self.joint_channels = {}
        self.signal_channels = {}
        self.writer.write_metadata("configuration",
                                   {k: json.dumps(v) for k, v in configuration.items()})
        self.cases_written: list[int] = []

    def _signals(self, topic):
        if topic not in self.signal_channels:
            self.signal_channels[topic] = foxglove.Channel(
                topic, message_encoding="json", context=self.context,
                schema=foxglove.Schema(name="ballbeam.Signals", encoding="jsonschema",
                                       data=json.dumps(SIGNAL_SCHEMA).encode()))
        return self.signal_channels[topic]

    def _joints(self, topic):
        if topic not in self.joint_channels:
            self.joint_channels[topic] = fch.JointStatesChannel(topic, context=self.context)
        return self.joint_channels[topic]

    def _scene_for(self, case: int) -> None:
        entities = []
        for k, model in enumerate(self.models):
            rgba = _COLORS.get(model, (0.6, 0.6, 0.6, 0.8))
            color = fm.Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])
            for body, (kind, centre, size) in shapes(self.params).items():
                pose = _pose(centre, (0, 0, 0, 1))
                vec = fm.Vector3(x=size[0], y=size[1], z=size[2])
                prim = {}
                if kind == "box":
                    prim["cubes"] = [fm.CubePrimitive(pose=pose, size=vec, color=color)]
                elif kind == "sphere":
                    prim["spheres"] = [fm.SpherePrimitive(pose=pose, size=vec, color=color)]
                else:  # cylinder with its axis along y: rotate z onto y
                    s = np.sqrt(0.5)
                    pose = _pose(centre, (s, 0, 0, s))
                    prim["cylinders"] = [fm.CylinderPrimitive(
                        pose=pose, size=fm.Vector3(x=size[0], y=size[2], z=size[1]),
                        bottom_scale=1.0, top_scale=1.0, color=color)]
                entities.append(fm.SceneEntity(timestamp=_stamp(0.0),
                                               frame_id=f"case{case}/{model}/{body}",
                                               id=f"case{case}/{model}/{body}",
                                               frame_locked=True, **prim))
        self.scene.log(fm.SceneUpdate(entities=entities), log_time=0)

    def write_case(self, case: int, trajectories: dict, metrics: dict) -> None:
        """One kept case: every model's sampled trajectory, and its metrics as metadata."""
        self._scene_for(case)
        for k, model in enumerate(self.models):
            tr = trajectories[model]
            t, z, e, res = tr["t"], tr["z"], tr["e"], tr["residual"]
            poses = body_poses(self.params, z, offset=(0.0, k * MODEL_SPACING, 0.0))
            joints = self._joints(f"/case{case}/{model}/joints")
            signals = self._signals(f"/case{case}/{model}/signals")
            for n in range(len(t)):
                stamp = _stamp(t[n])
                log_time = _ns(t[n])
                self.tf.log(fm.FrameTransforms(transforms=[
                    fm.FrameTransform(timestamp=stamp, parent_frame_id="world",
                                      child_frame_id=f"case{case}/{model}/{body}",
                                      translation=fm.Vector3(x=float(poses[body][0][n, 0]),
                                                             y=float(poses[body][0][n, 1]),
                                                             z=float(poses[body][0][n, 2])),
                                      rotation=fm.Quaternion(x=0.0, y=float(poses[body][1][n, 1]),
                                                             z=0.0, w=float(poses[body][1][n, 3])))
                    for body in BODIES]), log_time=log_time)
                joints.log(fm.JointStates(timestamp=stamp, joints=[
                    fm.JointState(name="r", position=float(z[n, 0]), velocity=float(z[n, 1])),
                    fm.JointState(name="theta", position=float(z[n, 2]), velocity=float(z[n, 3])),
                    fm.JointState(name="alpha", position=float(z[n, 5]))]), log_time=log_time)
                signals.log({"t": float(t[n]), "r": float(z[n, 0]), "r_dot": float(z[n, 1]),
                             "theta": float(z[n, 2]), "theta_dot": float(z[n, 3]),
                             "i": float(z[n, 4]), "alpha": float(z[n, 5]), "e": float(e[n]),
                             "residual": float(res[n])}, log_time=log_time)
        self.writer.write_metadata(f"case{case}", {k: json.dumps(v) for k, v in metrics.items()})
        self.cases_written.append(case)

    def write_chunk(self, part: dict) -> None:
        for case in sorted(part["kept"]):
            self.write_case(case, part["kept"][case], case_metrics(part, case))

    def close(self, *, kept: dict, interrupted: bool) -> None:
        self.writer.write_metadata("kept", {k: json.dumps(v) for k, v in kept.items()})
        self.writer.write_metadata("status", {"status": "interrupted" if interrupted else
                                              "complete",
                                              "cases_written": json.dumps(self.cases_written)})
        self.writer.close()


def case_metrics(part: dict, case: int) -> dict:
    """Per-pair metrics of one case of a finished chunk, JSON-ready."""
    local = int(np.flatnonzero(part["ids"] == case)[0])
    out = {}
    for key, pr in part["pairs"].items():
        out[key] = {"verdict": str(pr["verdict"][local]),
                    **{f"max_{v}": float(pr[f"max_{v}"][local]) for v in COMPARED}}
    return out
