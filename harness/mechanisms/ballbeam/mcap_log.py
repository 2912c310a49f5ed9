"""`run.mcap` for Foxglove: the kept cases of a run, in case order.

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
3D panel, one colour per model (:data:`harness.log_encoding.MODEL_COLORS`).
Metadata records: ``configuration`` (the run's settings), one ``case<N>`` per
kept case (its per-pair metrics), and at the end ``kept`` and ``status``
(complete or interrupted). Log times are simulation time.

The file is opened (header, configuration) when the run starts; the kept cases
are written when it closes, in case order: which cases a chunk passes on depends
on the chunks finished before it, so writing them as they come made the file
depend on the executor and the chunking. Identical runs now give identical bytes.
"""

from __future__ import annotations

import json
from pathlib import Path

import foxglove
import numpy as np
from foxglove import channels as fch
from foxglove import messages as fm

from reduced_model.params import StandParameters

from ...log_encoding import model_color
from ...log_encoding import ns as _ns
from ...log_encoding import pose as _pose
from ...log_encoding import stamp as _stamp
from .poses import BODIES, body_poses, shapes

MODEL_SPACING = 0.12   # m between the models of a case in the 3D panel
SIGNAL_SCHEMA = {
    "type": "object",
    "properties": {k: {"type": "number"} for k in
                   ("t", "r", "r_dot", "theta", "theta_dot", "i", "alpha", "e", "residual")},
}
GHOST_ALPHA = 0.8          # the reduced models' opacity in the 3D panel (MuJoCo: 1)


class KeptBuffer:
    """The kept cases' trajectories, held until a log closes, then handed out in case order.

    `run_validation` passes each finished chunk's candidates in ``part["kept"]`` and,
    as later chunks outrank them, deletes them from that same dict (only the running
    worst few per pair and the typical case stay in memory). Holding those dicts, not
    copies, holds exactly the survivors: memory stays bounded by the kept set whatever
    the number of cases. Only each candidate's small per-pair metrics are copied (and
    dropped with it).
    """

    def __init__(self):
        self._kept: list[dict] = []
        self._metrics: dict[int, dict] = {}

    def add(self, part: dict) -> None:
        self._kept = [k for k in self._kept if k] + [part["kept"]]
        for case in part["kept"]:
            self._metrics[int(case)] = case_metrics(part, case)
        live = self.cases()
        for case in [c for c in self._metrics if c not in live]:
            del self._metrics[case]

    def cases(self) -> set[int]:
        return {int(c) for k in self._kept for c in k}

    def final(self, kept: dict):
        """(case, trajectories, metrics) of the cases in `kept` (group -> ids), in case order."""
        held = {int(c): k[c] for k in self._kept for c in k}
        for case in sorted({int(c) for ids in kept.values() for c in ids}):
            if case in held:
                yield case, held[case], self._metrics.get(case, {})


class McapLog:
    """An MCAP file: the run's configuration at once, the kept cases when it closes."""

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
        self.buffer = KeptBuffer()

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
            rgb = [c / 255 for c in model_color(model)]
            color = fm.Color(r=rgb[0], g=rgb[1], b=rgb[2],
                             a=1.0 if model == "mujoco" else GHOST_ALPHA)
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
        """Hold a finished chunk's kept candidates (written at close)."""
        self.buffer.add(part)

    def close(self, *, kept: dict, interrupted: bool) -> None:
        """Write the kept cases (`kept`: group -> case ids) in case order, then the
        run's status, and finish the file."""
        for case, trajectories, metrics in self.buffer.final(kept):
            self.write_case(case, trajectories, metrics)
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
        out[key] = {"verdict": str(pr.verdict[local]),
                    **{f"max_{v}": float(m.max[local]) for v, m in pr.variables.items()}}
    return out
