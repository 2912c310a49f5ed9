"""`run.rrd` for the rerun viewer: the kept cases of any mechanism, with a blueprint that
fits them.

Entity tree, one subtree per kept case ``/case<N>`` (``<root>`` is the mechanism's
``log_root``: ``stand`` for the Ball-and-Beam, ``mechanism`` otherwise):

* ``/case<N>/<root>/<model>/<body>``: every body in 3D (Transform3D over time), its
  geoms ``.../<body>/<geom>`` static shapes from the MJCF; MuJoCo is drawn solid, the
  reduced models as wireframes over it. ``/case<N>/<root>/frame/<geom>``: the fixed frame.
* ``/case<N>/series/<var>/<model>`` for every state variable and input: scalars.
* ``/case<N>/discrepancy/<var>/mujoco_vs_<model>``: |mujoco - model| of the compared ones.
* ``/case<N>/residual/<model>``: |F(q)| of the constraints.
* ``/case<N>/info``: a markdown text: the colour key, why the case is kept, its verdicts.

The timeline is ``sim_time`` (simulation seconds); one colour per model everywhere
(:mod:`harness.outputs.encoding`). The blueprint has one tab per kept case: the 3D
view framed on the whole mechanism over the case, the key, and the time series (each
compared variable above its discrepancy, then the inputs and the residual), each with
its y range fitted to its data and no legend over the curves. Written at close, in
case order (:mod:`harness.outputs.kept`).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from .encoding import model_color
from .kept import KeptBuffer
from .scene import Scene, rotate, xyzw

__all__ = ["RerunLog", "blueprint", "camera", "project", "FOV_Y",
           "MIN_ASPECT", "FILL", "COLUMN_3D", "ROW_3D"]

#: rerun's 3D eye: vertical field of view (re_view_spatial `Eye::DEFAULT_FOV_Y`, 55 deg;
#: perspective, look-at with the given up vector).
FOV_Y = math.radians(55.0)
#: Shares of the window the 3D panel takes: width (the key has the rest of the top row)
#: and height (the plots have the rest).
COLUMN_3D, ROW_3D = 0.7, 0.4
#: The 3D panel's width / height is at least this: 0.7 of the window's width by 0.4 of
#: the height below the bars (about 3.5 at 1600x900, 2.7 at 4:3, 2.5 at 5:4).
MIN_ASPECT = 2.0
#: Share of the panel's half-width / half-height the mechanism may fill.
FILL = 0.95
#: The eye: along the plane's normal, a little to the right and above.
TILT = (0.2, 0.2)
GHOST_FILL = "majorwireframe"
GHOST_INFLATE = 0.001       # m per ghost layer
FRAME_COLOR = (120, 120, 130)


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


def camera(low, high, normal, up, aspect: float = MIN_ASPECT):
    """(position, look_target, eye_up) of an eye that frames the box [low, high]: every
    corner projects within `FILL` of the view for any panel at least `aspect` wide. The
    eye looks along -`normal` (from its positive side), tilted right and up."""
    low, high = np.asarray(low, float), np.asarray(high, float)
    target = (low + high) / 2
    corners = np.array([[x, y, z] for x in (low[0], high[0]) for y in (low[1], high[1])
                        for z in (low[2], high[2])])
    normal = np.asarray(normal, float) / np.linalg.norm(normal)
    up = np.asarray(up, float)
    up = up - np.dot(up, normal) * normal      # "up" in the view plane
    if np.linalg.norm(up) < 1e-9:               # looking along "up" (a model with no hinge
        helper = np.array([0.0, 0.0, 1.0]) if abs(normal[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        up = helper - np.dot(helper, normal) * normal   # and gravity along -normal)
    up /= np.linalg.norm(up)
    right = np.cross(up, normal)
    direction = normal + TILT[0] * right + TILT[1] * up
    direction /= np.linalg.norm(direction)
    size = max(float(np.max(high - low)), 1e-3)
    lo, hi = 0.05 * size, 100.0 * size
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
    v = np.concatenate([np.ravel(x) for x in values]) if values else np.zeros(0)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return (0.0, 1.0)
    lo, hi = (0.0 if floor_zero else float(v.min())), float(v.max())
    span = hi - lo
    pad = 0.08 * span if span > 0 else max(abs(hi) * 0.05, 1e-12)
    return (lo if floor_zero else lo - pad, hi + pad)


def data_ranges(trajectories: dict, models: list[str], mechanism) -> dict:
    """Plot key -> (lo, hi) of one case: each compared variable, each input, 'd_<var>',
    'residual'."""
    out = {}
    mj = trajectories.get("mujoco")
    for var in mechanism.defaults.compared:
        k = mechanism.column[var]
        out[var] = _fitted([trajectories[m]["z"][:, k] for m in models])
        if mj is not None:
            out[f"d_{var}"] = _fitted([np.abs(mj["z"][:, k] - trajectories[m]["z"][:, k])
                                       for m in models if m != "mujoco"] or [np.zeros(1)],
                                      floor_zero=True)
    for j, name in enumerate(mechanism.inputs):
        out[name] = _fitted([trajectories[m]["u"][:, j] for m in models])
    out["residual"] = _fitted([np.abs(trajectories[m]["residual"]) for m in models],
                              floor_zero=True)
    return out


def blueprint(cases: list[int], models: list[str], mechanism, framing: dict | None = None,
              ranges: dict | None = None) -> rrb.Blueprint:
    """One tab per case. `framing`: case -> (position, target, up) of its 3D eye;
    `ranges`: case -> :func:`data_ranges` (y axes fitted when given)."""
    ranges, framing = ranges or {}, framing or {}
    root_name = mechanism.hints.log_root
    units = {v.name: v.unit for v in mechanism.state_table}
    tabs = []
    for case in cases:
        root = f"/case{case}"
        fit = ranges.get(case, {})

        def plot(name, key, contents):
            axis = rrb.ScalarAxis(range=fit[key]) if key in fit else None
            return rrb.TimeSeriesView(name=name, contents=contents, axis_y=axis,
                                      plot_legend=rrb.PlotLegend(visible=False))
        eye = {}
        if case in framing:
            position, target, up = framing[case]
            eye = {"eye_controls": rrb.EyeControls3D(
                kind=rrb.components.Eye3DKind.Orbital, position=np.asarray(position).tolist(),
                look_target=np.asarray(target).tolist(), eye_up=np.asarray(up).tolist())}
        view3d = rrb.Spatial3DView(origin=f"{root}/{root_name}",
                                   name=f"case {case}: the {root_name}",
                                   line_grid=rrb.LineGrid3D(visible=False), **eye)
        info = rrb.TextDocumentView(origin=f"{root}/info", name="key")
        top = [plot(f"{v} [{units[v]}]", v, [f"{root}/series/{v}/{m}" for m in models])
               for v in mechanism.defaults.compared]
        top += [plot(f"{name} (input)", name, [f"{root}/series/{name}/{m}" for m in models])
                for name in mechanism.inputs]
        bottom = [plot(f"|Δ{v}| [{units[v]}]", f"d_{v}",
                       [f"{root}/discrepancy/{v}/mujoco_vs_{m}" for m in models
                        if m != "mujoco"]) for v in mechanism.defaults.compared]
        bottom.append(plot("|F(q)| residual", "residual",
                           [f"{root}/residual/{m}" for m in models]))
        columns = max(len(top), len(bottom))
        tabs.append(rrb.Vertical(rrb.Horizontal(view3d, info,
                                                column_shares=[COLUMN_3D, 1 - COLUMN_3D]),
                                 rrb.Grid(*top, *bottom, grid_columns=columns),
                                 row_shares=[ROW_3D, 1 - ROW_3D], name=f"case {case}"))
    return rrb.Blueprint(rrb.Tabs(*tabs) if tabs else rrb.Spatial3DView(origin="/"),
                         collapse_panels=True)


def info_text(case: int, models: list[str], groups: list[str], metrics: dict,
              rank_by: str) -> str:
    """The key: each model's colour, why the case is kept, its verdict per pair."""
    worst = [g.removeprefix("worst ") for g in groups if g.startswith("worst ")]
    why = []
    if worst:
        why.append("the worst of " + ", ".join(worst))
    why += [g for g in groups if not g.startswith("worst ")]
    lines = [f"### case {case}", "", "kept as " + (" and ".join(why) or "-"), "",
             "Δ: mujoco minus the model; |F(q)|: the loop constraints' residual", ""]
    for m in models:
        r, g, b = model_color(m)
        lines.append(f"* **{m}** `#{r:02x}{g:02x}{b:02x}` "
                     + ("solid" if m == "mujoco" else "wireframe"))
    lines.append("")
    for key, pr in metrics.items():
        worst_value = pr.get(f"max_{rank_by}")
        lines.append(f"* {key}: **{pr['verdict']}**"
                     + (f", |d {rank_by}| {worst_value:.1e}" if worst_value is not None else ""))
    return "\n".join(lines)


def _shape(g: dict, color, fill: str = "solid", grow: float = 0.0):
    """A rerun shape of one MJCF geom, in its body's frame."""
    s = g["size"]
    q = xyzw(g["quat"])
    radii = [0.0006]
    if g["kind"] == "box":
        return rr.Boxes3D(centers=[g["pos"]], half_sizes=[s[:3] + grow], quaternions=[q],
                          colors=[color], fill_mode=fill, radii=radii)
    if g["kind"] in ("sphere", "ellipsoid"):
        half = (s[:3] if g["kind"] == "ellipsoid" else np.array([s[0]] * 3)) + grow
        return rr.Ellipsoids3D(centers=[g["pos"]], half_sizes=[half], quaternions=[q],
                               colors=[color], fill_mode=fill, line_radii=radii)
    if g["kind"] == "cylinder":
        return rr.Cylinders3D(centers=[g["pos"]], lengths=[2 * s[1] + 2 * grow],
                              radii=[s[0] + grow], quaternions=[q], colors=[color],
                              fill_mode=fill, line_radii=radii)
    # Capsule: rerun's runs from its origin along +z.
    start = g["pos"] - rotate(g["quat"], [0.0, 0.0, s[1]])
    return rr.Capsules3D(lengths=[2 * s[1]], radii=[s[0] + grow], translations=[start],
                         quaternions=[q], colors=[color], fill_mode=fill, line_radii=radii)


class RerunLog:
    """A rerun recording saved to `path`; the kept cases are written at :meth:`close`."""

    def __init__(self, path: Path, mechanism, params, models):
        self.path = Path(path)
        self.mechanism = mechanism
        self.scene = Scene(mechanism, params)
        self.models = list(models)
        self.rec = rr.RecordingStream(f"{mechanism.name}_harness")
        self.rec.save(str(self.path))
        self.cases: list[int] = []
        self.ranges: dict[int, dict] = {}
        self.framing: dict[int, tuple] = {}
        self.buffer = KeptBuffer()

    def _shapes(self, case: int) -> None:
        root = f"/case{case}/{self.mechanism.hints.log_root}"
        for g in self.scene.frame_geoms:
            self.rec.log(f"{root}/frame/{g['name']}", _shape(g, FRAME_COLOR), static=True)
        ghosts = 0
        for model in self.models:
            solid = model == "mujoco"
            ghosts += 0 if solid else 1
            for g in self.scene.moving_geoms:
                body = self.scene.bodies[g["body"]]
                self.rec.log(f"{root}/{model}/{body}/{g['name']}",
                             _shape(g, model_color(model), "solid" if solid else GHOST_FILL,
                                    0.0 if solid else ghosts * GHOST_INFLATE), static=True)

    def _styles(self, case: int) -> None:
        def style(path, model):
            self.rec.log(path, rr.SeriesLines(colors=[model_color(model)], names=[model],
                                              widths=[4.0 if model == "mujoco" else 1.5]),
                         static=True)
        m = self.mechanism
        for model in self.models:
            for var in (*m.state_names, *m.inputs):
                style(f"/case{case}/series/{var}/{model}", model)
            style(f"/case{case}/residual/{model}", model)
            if model != "mujoco":
                for var in m.defaults.compared:
                    style(f"/case{case}/discrepancy/{var}/mujoco_vs_{model}", model)

    def write_case(self, case: int, trajectories: dict, metrics: dict | None = None,
                   groups: list[str] | None = None) -> None:
        """One case: the mechanism's motion, every series, the key; its framing and y
        ranges are noted for the blueprint."""
        m = self.mechanism
        self._shapes(case)
        self._styles(case)
        self.rec.log(f"/case{case}/info", rr.TextDocument(
            info_text(case, self.models, groups or [], metrics or {}, m.worst_by),
            media_type="text/markdown"), static=True)
        mj = trajectories.get("mujoco")
        boxes = []
        for model in self.models:
            tr = trajectories[model]
            t, z = tr["t"], tr["z"]
            index = [rr.TimeColumn("sim_time", duration=t)]
            pos, quat = self.scene.poses(z)
            boxes.append(self.scene.extent(pos, quat))
            for b, body in enumerate(self.scene.bodies):
                rr.send_columns(f"/case{case}/{m.hints.log_root}/{model}/{body}", indexes=index,
                                columns=rr.Transform3D.columns(translation=pos[:, b],
                                                               quaternion=quat[:, b]),
                                recording=self.rec)
            for k, var in enumerate(m.state_names):
                rr.send_columns(f"/case{case}/series/{var}/{model}", indexes=index,
                                columns=rr.Scalars.columns(scalars=z[:, k]), recording=self.rec)
                if mj is not None and model != "mujoco" and var in m.defaults.compared:
                    rr.send_columns(f"/case{case}/discrepancy/{var}/mujoco_vs_{model}",
                                    indexes=index, recording=self.rec,
                                    columns=rr.Scalars.columns(
                                        scalars=np.abs(mj["z"][:, k] - z[:, k])))
            for j, name in enumerate(m.inputs):
                rr.send_columns(f"/case{case}/series/{name}/{model}", indexes=index,
                                columns=rr.Scalars.columns(scalars=tr["u"][:, j]),
                                recording=self.rec)
            rr.send_columns(f"/case{case}/residual/{model}", indexes=index,
                            columns=rr.Scalars.columns(scalars=np.abs(tr["residual"])),
                            recording=self.rec)
        low = np.min([b[0] for b in boxes], axis=0)
        high = np.max([b[1] for b in boxes], axis=0)
        normal = self.scene.axis if self.scene.axis is not None else np.array([0.0, -1.0, 0.0])
        self.framing[case] = camera(low, high, normal, self.scene.up)
        self.ranges[case] = data_ranges(trajectories, self.models, m)
        self.cases.append(case)

    def write_chunk(self, part) -> None:
        """Hold a finished chunk's kept candidates (written at close)."""
        self.buffer.add(part)

    def close(self, *, kept: dict, interrupted: bool = False) -> None:
        """Write the kept cases (`kept`: group -> case ids) in case order, the blueprint
        fitted to them, and finish."""
        for case, trajectories, metrics in self.buffer.final(kept):
            groups = [g for g, ids in kept.items() if case in ids]
            self.write_case(case, trajectories, metrics, groups)
        self.rec.send_blueprint(blueprint(self.cases, self.models, self.mechanism,
                                          self.framing, self.ranges),
                                make_active=True, make_default=True)
        self.rec.flush()
        self.rec.disconnect()
