"""`run.rrd` for the rerun viewer: the kept cases, with a blueprint that fits them.

Entity tree, one subtree per kept case ``/case<N>``:

* ``/case<N>/stand/<model>/<body>``: the stand in 3D (Transform3D over time, a
  static shape). MuJoCo is drawn solid; the reduced models are ghosts over it.
  ``/case<N>/stand/frame/<part>``: the fixed frame (hinge O, post, axle, base).
* ``/case<N>/series/<var>/<model>`` for var in r, theta, alpha, i, e: scalars.
* ``/case<N>/discrepancy/<var>/mujoco_vs_<model>``: |mujoco - model|.
* ``/case<N>/residual/<model>``: |F(q)| of the constraint (1).
* ``/case<N>/info``: a markdown text: the colour key, why the case is kept, its verdicts.

The timeline is ``sim_time`` (simulation seconds). One colour per model
everywhere (:data:`harness.log_encoding.MODEL_COLORS`). The blueprint has one tab
per kept case: the 3D view framed on the whole stand, the key, and ten time
series (each variable above its discrepancy, then the voltage and the residual),
each with its y range fitted to its data and no legend over the curves.

The recording is opened when the run starts; the kept cases are written when it
closes, in case order, so that the file's content does not depend on which chunk
finished first (see :class:`harness.mechanisms.ballbeam.mcap_log.KeptBuffer`).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from reduced_model.params import StandParameters

from ...log_encoding import model_color
from .mcap_log import KeptBuffer
from .poses import BODIES, FRAME_COLOR, body_poses, frame_shapes, shapes, stand_extent

APP_ID = "ballbeam_harness"
SERIES = {"r": 0, "theta": 2, "alpha": 5, "i": 4}
UNITS = {"r": "m", "theta": "rad", "alpha": "rad", "i": "A", "e": "V"}
#: rerun's 3D eye: vertical field of view (re_view_spatial `Eye::DEFAULT_FOV_Y`, 55 deg;
#: perspective, look-at with the given up vector).
FOV_Y = math.radians(55.0)
#: Shares of the window the 3D panel takes: width (the key has the rest of the top row)
#: and height (the plots have the rest).
COLUMN_3D, ROW_3D = 0.7, 0.4
#: The 3D panel's width / height is at least this: 0.7 of the window's width by 0.4 of
#: the height below the bars (about 3.5 at 1600x900, 2.7 at 4:3, 2.5 at 5:4).
MIN_ASPECT = 2.0
#: Share of the panel's half-width / half-height the stand may fill (the rest is margin).
FILL = 0.95
#: Direction from the stand to the eye: in front of it (-y), a little to the right and above.
EYE_DIRECTION = np.array([0.2, -1.0, 0.2])
#: Depth (y) of everything drawn: the frame's parts and the ghosts sit within it.
DEPTH = (-0.02, 0.05)
#: The reduced models are drawn as wireframes over MuJoCo's solid stand (translucent
#: solids over it blended every colour into grey), each a little larger than the last.
GHOST_FILL = "majorwireframe"
GHOST_INFLATE = 0.001       # m per ghost layer


def entity_paths(case: int, models: list[str]) -> list[str]:
    """Every entity this log writes for one case (the subtree /case<N>), but the frame."""
    root = f"/case{case}"
    paths = [f"{root}/stand/{m}/{b}" for m in models for b in BODIES]
    paths += [f"{root}/series/{v}/{m}" for v in (*SERIES, "e") for m in models]
    paths += [f"{root}/discrepancy/{v}/mujoco_vs_{m}" for v in SERIES for m in models
              if m != "mujoco"]
    paths += [f"{root}/residual/{m}" for m in models]
    paths += [f"{root}/info"]
    return paths


# ----------------------------------------------------------------------------- framing
def _look_at(position, target, up):
    """World -> camera (x right, y up, z back), as in glam's look_at_rh."""
    f = np.asarray(target, float) - np.asarray(position, float)
    f /= np.linalg.norm(f)
    s = np.cross(f, up)
    s /= np.linalg.norm(s)
    u = np.cross(s, f)
    return np.array([s, u, -f]), np.asarray(position, float)


def project(points, position, target, up, aspect, fov_y=FOV_Y) -> np.ndarray:
    """Normalized device coordinates (x, y in [-1, 1] inside the view) of world points."""
    rot, eye = _look_at(position, target, up)
    cam = (np.atleast_2d(points) - eye) @ rot.T
    depth = -cam[:, 2]
    t = math.tan(fov_y / 2)
    return np.column_stack([cam[:, 0] / (depth * t * aspect), cam[:, 1] / (depth * t)])


def camera(params: StandParameters, aspect: float = MIN_ASPECT):
    """(position, look_target, eye_up) of an eye that frames the whole stand: every corner
    of its bounding box (:func:`stand_extent`, and `DEPTH`) projects within
    `FILL` of the view for any panel at least `aspect` wide."""
    x0, x1, z0, z1 = stand_extent(params)
    target = np.array([(x0 + x1) / 2, 0.0, (z0 + z1) / 2])
    corners = np.array([[x, y, z] for x in (x0, x1) for y in DEPTH for z in (z0, z1)])
    direction = EYE_DIRECTION / np.linalg.norm(EYE_DIRECTION)
    up = np.array([0.0, 0.0, 1.0])
    lo, hi = 0.05, 50.0
    for _ in range(60):     # bisection on the distance: the smallest that fits
        mid = (lo + hi) / 2
        ndc = project(corners, target + mid * direction, target, up, aspect)
        if np.abs(ndc).max() <= FILL:
            hi = mid
        else:
            lo = mid
    return target + hi * direction, target, up


def _fitted(values: list[np.ndarray], floor_zero: bool = False) -> tuple[float, float]:
    """A y range that shows every finite value, with 8 % of the span as margin."""
    v = np.concatenate([np.ravel(x) for x in values])
    v = v[np.isfinite(v)]
    if v.size == 0:
        return (0.0, 1.0)
    lo, hi = (0.0 if floor_zero else float(v.min())), float(v.max())
    span = hi - lo
    pad = 0.08 * span if span > 0 else max(abs(hi) * 0.05, 1e-12)
    return (lo if floor_zero else lo - pad, hi + pad)


def data_ranges(trajectories: dict, models: list[str]) -> dict:
    """Plot key -> (lo, hi) of one case: 'r', ..., 'e', 'd_r', ..., 'residual'."""
    out = {}
    for var, k in SERIES.items():
        out[var] = _fitted([trajectories[m]["z"][:, k] for m in models])
        mj = trajectories.get("mujoco")
        if mj is not None:
            out[f"d_{var}"] = _fitted([np.abs(mj["z"][:, k] - trajectories[m]["z"][:, k])
                                       for m in models if m != "mujoco"] or [np.zeros(1)],
                                      floor_zero=True)
    out["e"] = _fitted([trajectories[m]["e"] for m in models])
    out["residual"] = _fitted([np.abs(trajectories[m]["residual"]) for m in models],
                              floor_zero=True)
    return out


def blueprint(cases: list[int], models: list[str], params: StandParameters,
              ranges: dict | None = None) -> rrb.Blueprint:
    """One tab per case. `ranges`: case -> :func:`data_ranges` (y axes fitted when given)."""
    position, target, up = camera(params)
    ranges = ranges or {}
    tabs = []
    for case in cases:
        root = f"/case{case}"
        fit = ranges.get(case, {})

        def plot(name, key, contents):
            axis = rrb.ScalarAxis(range=fit[key]) if key in fit else None
            return rrb.TimeSeriesView(name=name, contents=contents, axis_y=axis,
                                      plot_legend=rrb.PlotLegend(visible=False))

        stand = rrb.Spatial3DView(
            origin=f"{root}/stand", name=f"case {case}: the stand",
            eye_controls=rrb.EyeControls3D(kind=rrb.components.Eye3DKind.Orbital,
                                           position=position.tolist(),
                                           look_target=target.tolist(), eye_up=up.tolist()),
            line_grid=rrb.LineGrid3D(visible=False))
        info = rrb.TextDocumentView(origin=f"{root}/info", name="key")
        top = [plot(f"{v} [{UNITS[v]}]", v, [f"{root}/series/{v}/{m}" for m in models])
               for v in SERIES]
        top.append(plot("e [V]", "e", [f"{root}/series/e/{m}" for m in models]))
        bottom = [plot(f"|Δ{v}| [{UNITS[v]}]", f"d_{v}",
                       [f"{root}/discrepancy/{v}/mujoco_vs_{m}" for m in models
                        if m != "mujoco"]) for v in SERIES]
        bottom.append(plot("|F(q)| residual [m]", "residual",
                           [f"{root}/residual/{m}" for m in models]))
        tabs.append(rrb.Vertical(rrb.Horizontal(stand, info, column_shares=[COLUMN_3D, 1 - COLUMN_3D]),
                                 rrb.Grid(*top, *bottom, grid_columns=5),
                                 row_shares=[ROW_3D, 1 - ROW_3D], name=f"case {case}"))
    return rrb.Blueprint(rrb.Tabs(*tabs) if tabs else rrb.Spatial3DView(origin="/"),
                         collapse_panels=True)


def info_text(case: int, models: list[str], groups: list[str], metrics: dict) -> str:
    """The key: each model's colour, why the case is kept, its verdict per pair."""
    worst = [g.removeprefix("worst ") for g in groups if g.startswith("worst ")]
    why = []
    if worst:
        why.append("the worst of " + ", ".join(worst))
    why += [g for g in groups if not g.startswith("worst ")]
    lines = [f"### case {case}", "", "kept as " + (" and ".join(why) or "-"), "",
             "Δ: mujoco minus the model; |F(q)|: the loop constraint's residual", ""]
    for m in models:
        r, g, b = model_color(m)
        lines.append(f"* **{m}** `#{r:02x}{g:02x}{b:02x}` "
                     + ("solid" if m == "mujoco" else "wireframe"))
    lines.append("")
    for key, pr in metrics.items():
        lines.append(f"* {key}: **{pr['verdict']}**, |d theta| {pr['max_theta']:.1e} rad")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- the log
class RerunLog:
    """A rerun recording saved to `path`; the kept cases are written at :meth:`close`."""

    def __init__(self, path: Path, params: StandParameters, models):
        self.path = Path(path)
        self.params = params
        self.models = list(models)
        self.rec = rr.RecordingStream(APP_ID)
        self.rec.save(str(self.path))
        self.cases: list[int] = []
        self.ranges: dict[int, dict] = {}
        self.buffer = KeptBuffer()

    def _shapes(self, case: int) -> None:
        def shape(kind, centre, size, color, fill="solid", grow=0.0):
            half = [s / 2 + grow for s in size]
            if kind == "sphere":
                return rr.Ellipsoids3D(centers=[centre], half_sizes=[half], colors=[color],
                                       fill_mode=fill, line_radii=[0.0006])
            if kind == "cylinder_y":
                return rr.Cylinders3D(centers=[centre], lengths=[size[1] + 2 * grow],
                                      radii=[half[0]], colors=[color], fill_mode=fill,
                                      line_radii=[0.0006],
                                      rotation_axis_angles=[rr.RotationAxisAngle(
                                          axis=[1, 0, 0], degrees=90)])
            return rr.Boxes3D(centers=[centre], half_sizes=[half], colors=[color],
                              fill_mode=fill, radii=[0.0006])

        for part, (kind, centre, size) in frame_shapes(self.params).items():
            self.rec.log(f"/case{case}/stand/frame/{part}",
                         shape(kind, centre, size, FRAME_COLOR), static=True)
        ghosts = 0
        for model in self.models:
            solid = model == "mujoco"
            ghosts += 0 if solid else 1
            for body, (kind, centre, size) in shapes(self.params).items():
                self.rec.log(f"/case{case}/stand/{model}/{body}",
                             shape(kind, centre, size, model_color(model),
                                   "solid" if solid else GHOST_FILL,
                                   0.0 if solid else ghosts * GHOST_INFLATE), static=True)

    def _styles(self, case: int) -> None:
        def style(path, model):
            self.rec.log(path, rr.SeriesLines(colors=[model_color(model)], names=[model],
                                              widths=[4.0 if model == "mujoco" else 1.5]),
                         static=True)
        for model in self.models:
            for var in (*SERIES, "e"):
                style(f"/case{case}/series/{var}/{model}", model)
            style(f"/case{case}/residual/{model}", model)
            if model != "mujoco":
                for var in SERIES:
                    style(f"/case{case}/discrepancy/{var}/mujoco_vs_{model}", model)

    def write_case(self, case: int, trajectories: dict, metrics: dict | None = None,
                   groups: list[str] | None = None) -> None:
        """One case: the stand's motion, every series, the key; its y ranges are noted."""
        self._shapes(case)
        self._styles(case)
        self.rec.log(f"/case{case}/info", rr.TextDocument(
            info_text(case, self.models, groups or [], metrics or {}),
            media_type="text/markdown"), static=True)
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
        self.ranges[case] = data_ranges(trajectories, self.models)
        self.cases.append(case)

    def write_chunk(self, part: dict) -> None:
        """Hold a finished chunk's kept candidates (written at close)."""
        self.buffer.add(part)

    def close(self, *, kept: dict, interrupted: bool = False) -> None:
        """Write the kept cases (`kept`: group -> case ids) in case order, the blueprint
        fitted to them, and finish."""
        for case, trajectories, metrics in self.buffer.final(kept):
            groups = [g for g, ids in kept.items() if case in ids]
            self.write_case(case, trajectories, metrics, groups)
        self.rec.send_blueprint(blueprint(self.cases, self.models, self.params, self.ranges),
                                make_active=True, make_default=True)
        self.rec.flush()
        self.rec.disconnect()
