"""`run.rrd` for the rerun viewer, streamed chunk by chunk, with a blueprint.

Entity tree, one subtree per kept case ``/case<N>``:

* ``/case<N>/stand/<model>/<body>``: the stand in 3D (Transform3D over time, a
  static shape). MuJoCo is drawn solid; the reduced models are ghosts over it.
* ``/case<N>/series/<var>/<model>`` for var in r, theta, alpha, i, e: scalars.
* ``/case<N>/discrepancy/<var>/<pair>``: |a - b| of the MuJoCo pairs.
* ``/case<N>/residual/<model>``: |F(q)| of the constraint (1).

The timeline is ``sim_time`` (simulation seconds). The blueprint has one tab
per kept case: the 3D view, and time series of each variable, the
discrepancy and the residual.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from reduced_model.params import StandParameters

from .stand_poses import BODIES, body_poses, shapes

APP_ID = "ballbeam_harness"
SERIES = {"r": 0, "theta": 2, "alpha": 5, "i": 4}
_COLORS = {"mujoco": (220, 50, 50, 255), "redundant": (60, 110, 230, 90),
           "multipliers": (50, 190, 100, 90), "linearized": (230, 150, 30, 90)}


def entity_paths(case: int, models: list[str]) -> list[str]:
    """Every entity this log writes for one case (the subtree /case<N>)."""
    root = f"/case{case}"
    paths = [f"{root}/stand/{m}/{b}" for m in models for b in BODIES]
    paths += [f"{root}/series/{v}/{m}" for v in (*SERIES, "e") for m in models]
    paths += [f"{root}/discrepancy/{v}/mujoco_vs_{m}" for v in SERIES for m in models
              if m != "mujoco"]
    paths += [f"{root}/residual/{m}" for m in models]
    return paths


def blueprint(cases: list[int], models: list[str]) -> rrb.Blueprint:
    tabs = []
    for case in cases:
        root = f"/case{case}"
        views = [rrb.Spatial3DView(origin=f"{root}/stand", name=f"case {case}: stand")]
        for var in ("r", "theta", "alpha", "i", "e"):
            views.append(rrb.TimeSeriesView(
                name=f"{var}", contents=[f"{root}/series/{var}/{m}" for m in models]))
        views.append(rrb.TimeSeriesView(name="discrepancy |mujoco - model|",
                                        contents=[f"{root}/discrepancy/**"]))
        views.append(rrb.TimeSeriesView(name="constraint residual |F(q)|",
                                        contents=[f"{root}/residual/**"]))
        tabs.append(rrb.Horizontal(views[0], rrb.Grid(*views[1:]), column_shares=[2, 3],
                                   name=f"case {case}"))
    return rrb.Blueprint(rrb.Tabs(*tabs) if tabs else rrb.Spatial3DView(origin="/"),
                         collapse_panels=True)


class RerunLog:
    """A rerun recording saved to `path`, appended one chunk of kept cases at a time."""

    def __init__(self, path: Path, params: StandParameters, models):
        self.path = Path(path)
        self.params = params
        self.models = list(models)
        self.rec = rr.RecordingStream(APP_ID)
        self.rec.save(str(self.path))
        self.cases: list[int] = []

    def _shapes(self, case: int) -> None:
        for model in self.models:
            color = _COLORS.get(model, (150, 150, 150, 90))
            for body, (kind, centre, size) in shapes(self.params).items():
                path = f"/case{case}/stand/{model}/{body}"
                half = [s / 2 for s in size]
                if kind == "sphere":
                    shape = rr.Ellipsoids3D(centers=[centre], half_sizes=[half], colors=[color],
                                            fill_mode="solid")
                elif kind == "cylinder_y":
                    shape = rr.Cylinders3D(centers=[centre], lengths=[size[1]],
                                           radii=[size[0] / 2], colors=[color],
                                           rotation_axis_angles=[rr.RotationAxisAngle(
                                               axis=[1, 0, 0], degrees=90)], fill_mode="solid")
                else:
                    shape = rr.Boxes3D(centers=[centre], half_sizes=[half], colors=[color],
                                       fill_mode="solid")
                self.rec.log(path, shape, static=True)

    def write_case(self, case: int, trajectories: dict) -> None:
        self._shapes(case)
        mj = trajectories.get("mujoco")
        for model in self.models:
            tr = trajectories[model]
            t, z = tr["t"], tr["z"]
            index = [rr.TimeColumn("sim_time", duration=t)]
            for body, (pos, quat) in body_poses(self.params, z).items():
                rr.send_columns(f"/case{case}/stand/{model}/{body}", indexes=index,
                                columns=rr.Transform3D.columns(translation=pos, quaternion=quat),
                                recording=self.rec)
            for var, k in SERIES.items():
                rr.send_columns(f"/case{case}/series/{var}/{model}", indexes=index,
                                columns=rr.Scalars.columns(scalars=z[:, k]), recording=self.rec)
                if mj is not None and model != "mujoco":
                    rr.send_columns(f"/case{case}/discrepancy/{var}/mujoco_vs_{model}",
                                    indexes=index,
                                    columns=rr.Scalars.columns(scalars=np.abs(mj["z"][:, k] - z[:, k])),
                                    recording=self.rec)
            rr.send_columns(f"/case{case}/series/e/{model}", indexes=index,
                            columns=rr.Scalars.columns(scalars=tr["e"]), recording=self.rec)
            rr.send_columns(f"/case{case}/residual/{model}", indexes=index,
                            columns=rr.Scalars.columns(scalars=np.abs(tr["residual"])),
                            recording=self.rec)
        self.cases.append(case)

    def write_chunk(self, part: dict) -> None:
        for case in sorted(part["kept"]):
            self.write_case(case, part["kept"][case])

    def close(self, *, kept: dict, interrupted: bool = False) -> None:
        """Send the blueprint of the kept cases (`kept`: group -> case ids) and finish."""
        cases = sorted({c for ids in kept.values() for c in ids})
        self.rec.send_blueprint(blueprint(cases, self.models), make_active=True,
                                make_default=True)
        self.rec.flush()
        self.rec.disconnect()
