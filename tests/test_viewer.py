"""`harness view`: which run it opens, the web viewer (a real browser), the blueprint's framing,
colours and fitted plots, and that no viewer process outlives it."""

from __future__ import annotations

import base64
import fcntl
import json
import math
import os
import select
import signal
import socket
import subprocess
import sys
import tempfile
import time
import zlib
from pathlib import Path

import numpy as np
import pytest
import rerun.chunk as rc
from helpers.cli import run_cli
from mcap.reader import make_reader

from reduced_model.mechanisms.ballbeam import PRESETS

P = PRESETS["quanser"]
MODELS = ["mujoco", "redundant"]
CLI = [sys.executable, "-m", "harness.cli"]


def _validate(out: Path, *extra: str, cwd: Path | None = None, **kw):
    return subprocess.run([*CLI, "validate", "--cases", "6", "--duration", "0.4", "--models",
                           ",".join(MODELS), "--out", str(out), *extra],
                          capture_output=True, text=True, timeout=300, cwd=cwd, **kw)


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """A working directory with one finished run, logs/ok."""
    root = tmp_path_factory.mktemp("view")
    res = _validate(root / "logs" / "ok")
    assert res.returncode == 0, res.stderr
    return root


# ----------------------------------------------------------------------------- processes
def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _listeners(port: int) -> list[str]:
    """Local addresses listening on `port`, from /proc/net/tcp{,6} (state 0A = LISTEN)."""
    found = []
    for name in ("tcp", "tcp6"):
        path = Path("/proc/net") / name
        if not path.exists():
            continue
        for line in path.read_text().splitlines()[1:]:
            cols = line.split()
            addr, hexport = cols[1].rsplit(":", 1)
            if cols[3] == "0A" and int(hexport, 16) == port:
                found.append(f"{name}:{addr}")
    return found


def _free_pair() -> int:
    """A port P with P and P+1 free on 127.0.0.1."""
    for _ in range(50):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        if port < 65534 and not _listeners(port) and not _listeners(port + 1):
            return port
    raise RuntimeError("no free port pair")


class _View:
    """`harness view [RUN] --web` as a subprocess: its printed URL, its viewer process."""

    def __init__(self, cwd: Path, *args: str):
        import threading
        self.port = _free_pair()
        self.proc = subprocess.Popen([*CLI, "view", *args, "--web", "--port", str(self.port)],
                                     cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True, start_new_session=True)
        self.out: list[str] = []
        self.err: list[str] = []
        for stream, lines in ((self.proc.stdout, self.out), (self.proc.stderr, self.err)):
            threading.Thread(target=lambda st=stream, ln=lines: ln.extend(iter(st.readline, "")),
                             daemon=True).start()
        deadline = time.time() + 60
        # The line is printed once the viewer's ports listen (the viewer's own first-run
        # notice may come before it).
        while time.time() < deadline and not any("serving" in ln for ln in self.out):
            assert self.proc.poll() is None, "".join(self.err)
            time.sleep(0.05)
        self.line = next(ln for ln in self.out if "serving" in ln)
        self.url = next(w for w in self.line.split() if w.startswith("http://"))
        kids = _children(self.proc.pid)
        assert len(kids) == 1, kids
        self.viewer = kids[0]

    def harness_lines(self) -> list[str]:
        """What `harness view` itself said on stderr (the viewer's log lines aside)."""
        return [ln for ln in self.err if ln.startswith("harness view")]

    def stop(self, sig=signal.SIGINT) -> int:
        self.proc.send_signal(sig)
        return self.proc.wait(timeout=20)

    def wait_gone(self, timeout=10.0) -> bool:
        deadline = time.time() + timeout
        while time.time() < deadline:
            if not _alive(self.viewer) and not _listeners(self.port) \
                    and not _listeners(self.port + 1):
                return True
            time.sleep(0.1)
        return False

    def cleanup(self):      # only the two processes this test started
        for pid in (self.proc.pid, self.viewer):
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
        if self.proc.poll() is None:
            self.proc.wait()


def test_web_view_prints_the_run_url_binds_loopback_and_leaves_nothing_behind(logs):
    view = _View(logs, "logs/ok")
    try:
        cmdline = Path(f"/proc/{view.viewer}/cmdline").read_bytes().split(b"\0")
        # The real viewer binary, not the `rerun` Python wrapper (whose death leaves it behind).
        assert Path(os.readlink(f"/proc/{view.viewer}/exe")).name == "rerun"
        assert str(logs / "logs/ok/run.rrd").encode() in cmdline or b"logs/ok/run.rrd" in cmdline
        # The printed address carries the recording to open; without it the page is
        # rerun's welcome screen (what a wrong URL shows).
        assert view.url == (f"http://127.0.0.1:{view.port}/?url=rerun%2Bhttp%3A%2F%2F"
                            f"127.0.0.1%3A{view.port + 1}%2Fproxy")
        # Both ports (page and data) on the loopback interface only.
        assert _listeners(view.port) == ["tcp:0100007F"]
        assert _listeners(view.port + 1) == ["tcp:0100007F"]
        assert view.stop(signal.SIGINT) == 0, "".join(view.err)
        assert view.wait_gone(), "the viewer outlived `harness view` (Ctrl-C)"
    finally:
        view.cleanup()


def test_web_view_killed_takes_its_viewer_with_it(logs):
    view = _View(logs, "logs/ok")
    try:
        os.kill(view.proc.pid, signal.SIGKILL)    # no handler runs: the kernel's death signal
        view.proc.wait(timeout=10)
        assert view.wait_gone(), "the viewer outlived `harness view` (SIGKILL)"
    finally:
        view.cleanup()


def test_web_view_refuses_a_port_in_use(logs):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        res = subprocess.run([*CLI, "view", "logs/ok", "--web", "--port", str(port)], cwd=logs,
                             capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    assert res.stderr.count("\n") == 1 and "--port" in res.stderr, res.stderr


# ----------------------------------------------------------------------------- incomplete runs
def test_view_skips_a_killed_run_and_refuses_it_when_named(logs):
    work = logs
    killed = work / "logs" / "killed"
    proc = subprocess.Popen([*CLI, "validate", "--cases", "40", "--chunk-size", "2",
                             "--workers", "1", "--duration", "0.5", "--models", ",".join(MODELS),
                             "--out", str(killed)], cwd=work,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    partial = work / "logs" / "killed.partial"
    deadline = time.time() + 120
    try:     # kill -9 once a chunk is through (its rows are on disk)
        while time.time() < deadline and not list((partial / ".cases").glob("*.csv")):
            time.sleep(0.1)
        time.sleep(0.5)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    assert (partial / "run.rrd").exists()
    # The killed run's MCAP is not readable.
    with open(partial / "run.mcap", "rb") as fh, pytest.raises(Exception):
        list(make_reader(fh).iter_messages())
    os.utime(partial / "run.rrd")          # the newest run.rrd under logs/

    view = _View(work)                     # no RUN: the latest finished one
    try:
        lines = view.harness_lines()
        assert len(lines) == 1 and "incomplete" in lines[0] and "killed.partial" in lines[0]
        assert "logs/ok" in view.line
        cmdline = Path(f"/proc/{view.viewer}/cmdline").read_bytes()
        assert b"logs/ok/run.rrd" in cmdline and b"partial" not in cmdline
        assert view.stop() == 0
        assert view.wait_gone()
    finally:
        view.cleanup()

    res = subprocess.run([*CLI, "view", str(partial)], cwd=work, capture_output=True,
                         text=True, timeout=60)
    assert res.returncode == 2
    assert res.stderr.count("\n") == 1 and "RUN" in res.stderr and "incomplete" in res.stderr


def test_view_refuses_a_run_without_its_finished_marker(logs, tmp_path):
    import shutil
    run = tmp_path / "no-summary"
    shutil.copytree(logs / "logs" / "ok", run)
    (run / "summary.json").unlink()
    res = subprocess.run([*CLI, "view", str(run)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "incomplete" in res.stderr and res.stderr.count("\n") == 1
    # A truncated MCAP (its writer killed) with every other file in place.
    run2 = tmp_path / "truncated"
    shutil.copytree(logs / "logs" / "ok", run2)
    data = (run2 / "run.mcap").read_bytes()
    (run2 / "run.mcap").write_bytes(data[: len(data) // 2])
    res = subprocess.run([*CLI, "view", str(run2)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "truncated" in res.stderr


# ----------------------------------------------------------------------------- blueprint
def _blueprint(rrd: Path) -> dict:
    """entity path -> {component: value} of the recording's blueprint, as the viewer gets it."""
    reader = rc.RrdReader(str(rrd))
    (store,) = reader.blueprints()
    out: dict[str, dict] = {}
    for chunk in reader.stream(store=store).to_chunks():
        for row in chunk.to_record_batch().to_pylist():
            out.setdefault(str(chunk.entity_path), {}).update(
                {k: v for k, v in row.items() if ":" in k and v is not None})
    return out


def _views(bp: dict) -> dict:
    views = {}
    for path, comps in bp.items():
        parts = path.strip("/").split("/")
        if parts[0] == "view":
            v = views.setdefault(parts[1], {})
            v.update(comps if len(parts) == 2 else {f"{parts[2]}.{k.split(':', 1)[1]}": x
                                                     for k, x in comps.items()})
    return views


def _project(points, position, target, up, aspect, fov_y):
    """Pinhole projection of a look-at eye (glam's look_at_rh and perspective_rh):
    normalized device coordinates, inside the view when |x|, |y| <= 1."""
    position, target, up = (np.asarray(v, float) for v in (position, target, up))
    f = (target - position) / np.linalg.norm(target - position)
    right = np.cross(f, up) / np.linalg.norm(np.cross(f, up))
    true_up = np.cross(right, f)
    rel = np.asarray(points, float) - position
    depth = rel @ f
    assert np.all(depth > 0), "a point behind the eye"
    t = math.tan(fov_y / 2)
    return np.column_stack([(rel @ right) / (depth * t * aspect), (rel @ true_up) / (depth * t)])


def _stand_points(p, theta, alpha, r) -> np.ndarray:
    """The stand from its parameters alone, at the poses (theta, alpha, r) of a run: hinge O
    at the origin, the chute to A = L (cos alpha, 0, sin alpha), the ball (radius R) on it
    at r, the whole drive wheel's rim (radius d about O1 = (L - d, 0, -l)), and the lever
    from the wheel's pin B = O1 + d (cos theta, 0, sin theta) to A."""
    o1 = np.array([p.L - p.d, 0.0, -p.l])
    pts = [o1 + p.d * np.array([math.cos(u), 0, math.sin(u)])
           for u in np.linspace(0, 2 * math.pi, 73)]
    for th, al, rr_ in zip(theta, alpha, r):
        along = np.array([math.cos(al), 0, math.sin(al)])
        normal = np.array([-math.sin(al), 0, math.cos(al)])
        tip = p.L * along
        pin = o1 + p.d * np.array([math.cos(th), 0, math.sin(th)])
        ball = rr_ * along + p.R * normal
        pts += [np.zeros(3), tip, ball + p.R * normal, ball - p.R * along, ball + p.R * along]
        pts += [pin + s_ * (tip - pin) for s_ in (0.0, 0.5, 1.0)]
    return np.array(pts, dtype=float)


@pytest.fixture(scope="module")
def rrd(logs):
    return logs / "logs" / "ok" / "run.rrd"


def test_blueprint_3d_view_frames_the_whole_stand(rrd):
    """Each case's eye frames the stand at every pose its models pass through, computed
    here from the parameters and the logged r, theta, alpha (not from the MJCF's geoms
    the log draws), for every window shape; and the stand fills the view, not a speck."""
    bp = _blueprint(rrd)
    views = _views(bp)
    store = rc.RrdReader(str(rrd)).stream().collect()
    spatial = [v for v in views.values()
               if v.get("ViewBlueprint:class_identifier") == ["3D"]]
    assert spatial, "no 3D view"
    # The 3D panel's shape from the layout: it is the first of a Horizontal container
    # (column shares) in the first of a Vertical one (row shares).
    containers = {p.split("/")[-1]: c for p, c in bp.items() if p.startswith("/container/")}
    parent = {item.split("/")[-1]: cid for cid, c in containers.items()
              for item in c.get("ContainerBlueprint:contents", [])}
    for vid, v in views.items():
        if v not in spatial:
            continue
        case = v["ViewBlueprint:space_origin"][0].split("/")[1]
        poses = [np.concatenate([_series(store, f"/{case}/series/{name}/{m}") for m in MODELS])
                 for name in ("theta", "alpha", "r")]
        assert len(poses[0]) > 10 and len({len(x) for x in poses}) == 1
        points = _stand_points(P, *poses)
        row = containers[parent[vid]]
        col_share = row["ContainerBlueprint:col_shares"][0] / sum(row["ContainerBlueprint:col_shares"])
        tab = containers[parent[parent[vid]]]
        row_share = tab["ContainerBlueprint:row_shares"][0] / sum(tab["ContainerBlueprint:row_shares"])
        pos = v["EyeControls3D.position"][0]
        target = v["EyeControls3D.look_target"][0]
        up = v["EyeControls3D.eye_up"][0]
        # rerun's eye: 55 deg vertical field of view (re_view_spatial Eye::DEFAULT_FOV_Y).
        # Window sizes: the screenshot's 1600x900, a 4:3 1024x768 and a tall 1280x1024; about
        # 120 points of each height go to the top bar, tab bar, view titles and time panel.
        for w, h in ((1600, 900), (1024, 768), (1280, 1024)):
            aspect = col_share * w / (row_share * (h - 120))
            ndc = _project(points, pos, target, up, aspect, math.radians(55))
            assert np.abs(ndc).max() <= 1.0, (case, w, h, np.abs(ndc).max(axis=0))
            # Framed, not a speck: the stand spans more than half the view one way.
            span = np.ptp(ndc, axis=0) / 2
            assert span.max() > 0.5, (case, w, h, span)


def _series(store, entity):
    df = store.reader(index="sim_time", contents=[entity]).to_pandas()
    col = f"{entity}:Scalars:scalars"
    return np.concatenate(df[col].dropna().to_numpy()) if col in df else np.zeros(0)


def test_every_plot_is_fitted_and_has_no_legend_over_it(rrd):
    views = _views(_blueprint(rrd))
    store = rc.RrdReader(str(rrd)).stream().collect()
    plots = [v for v in views.values()
             if v.get("ViewBlueprint:class_identifier") == ["TimeSeries"]]
    assert len(plots) >= 10
    for v in plots:
        name = v["ViewBlueprint:display_name"][0]
        assert v.get("PlotLegend.visible") == [False], name
        lo, hi = v["ScalarAxis.range"][0]
        entities = [q.lstrip("+ ").strip() for q in v["ViewContents.query"]]
        values = np.concatenate([_series(store, e) for e in entities])
        assert values.size, name
        vmin, vmax = values.min(), values.max()
        span = hi - lo
        # Every sample inside; at most 10 % of the axis above the data and below it
        # (the range adds 8 %), except that |.| plots start at 0.
        assert lo <= vmin and vmax <= hi, (name, lo, hi, vmin, vmax)
        assert (hi - vmax) <= 0.1 * span, name
        assert (vmin - lo) <= 0.1 * span or (lo == 0.0 and vmin >= 0.0), name


def _static(store, entity):
    df = store.reader(index=None, contents=[entity]).to_pandas()
    return {c.split(":", 1)[1]: df[c].iloc[0] for c in df.columns if ":" in c}


def _rgb(packed) -> tuple:
    v = int(np.asarray(packed).ravel()[0])       # 0xRRGGBBAA
    return (v >> 24) & 255, (v >> 16) & 255, (v >> 8) & 255


def test_one_colour_per_model_in_every_panel(rrd):
    store = rc.RrdReader(str(rrd)).stream().collect()
    summary = json.loads((rrd.parent / "summary.json").read_text())
    case = sorted({c for ids in summary["kept_cases"].values() for c in ids})[0]
    colours = {}
    for model in MODELS:
        seen = set()
        # Every geom of the MJCF's bodies, drawn under /case<N>/stand/<model>/<body>/<geom>.
        geoms = [f"/case{case}/stand/{model}/{body}/{geom}" for body, geom in
                 (("beam", "chute"), ("ball", "ball"), ("wheel", "wheel_disk"),
                  ("wheel", "crank"), ("lever", "lever_rod"))]
        for path in geoms:
            comps = _static(store, path)
            seen.add(_rgb(next(v for k, v in comps.items() if k.endswith(":colors"))))
        for path in [f"/case{case}/series/{v}/{model}" for v in ("r", "theta", "alpha", "i", "e")] \
                + [f"/case{case}/residual/{model}"] \
                + ([f"/case{case}/discrepancy/{v}/mujoco_vs_{model}"
                    for v in ("r", "theta", "alpha", "i")] if model != "mujoco" else []):
            seen.add(_rgb(_static(store, path)["SeriesLines:colors"]))
        assert len(seen) == 1, (model, seen)
        colours[model] = seen.pop()
    assert len(set(colours.values())) == len(MODELS), colours


# ----------------------------------------------------------------------------- screenshots
def _png_rgb(data: bytes) -> np.ndarray:
    """Decode an 8-bit RGB/RGBA PNG (stdlib only) to an h x w x 3 array."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, idat, width = 8, b"", 0
    while pos < len(data):
        n = int.from_bytes(data[pos:pos + 4], "big")
        kind, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + n]
        if kind == b"IHDR":
            width, height = int.from_bytes(body[:4], "big"), int.from_bytes(body[4:8], "big")
            depth, ctype = body[8], body[9]
            assert depth == 8 and ctype in (2, 6), (depth, ctype)
            ch = 3 if ctype == 2 else 4
        elif kind == b"IDAT":
            idat += body
        pos += 12 + n
    raw = zlib.decompress(idat)
    stride = width * ch
    out = np.zeros((height, stride), dtype=np.int16)
    prev = np.zeros(stride, dtype=np.int16)
    for y in range(height):
        ftype = raw[y * (stride + 1)]
        line = np.frombuffer(raw, np.uint8, stride, y * (stride + 1) + 1).astype(np.int16)
        if ftype == 0:
            cur = line
        elif ftype == 2:
            cur = (line + prev) & 255
        else:                                   # 1 (sub), 3 (average), 4 (Paeth): per byte
            cur = np.zeros(stride, dtype=np.int16)
            for x in range(stride):
                a = cur[x - ch] if x >= ch else 0
                b, c = prev[x], (prev[x - ch] if x >= ch else 0)
                if ftype == 1:
                    pred = a
                elif ftype == 3:
                    pred = (a + b) // 2
                else:
                    p_ = a + b - c
                    pa, pb, pc = abs(p_ - a), abs(p_ - b), abs(p_ - c)
                    pred = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
                cur[x] = (line[x] + pred) & 255
        out[y], prev = cur, cur
    return out.reshape(height, width, ch)[:, :, :3]


def _count_near(img: np.ndarray, rgb, tol=40) -> int:
    return int((np.abs(img - np.array(rgb)).max(axis=2) <= tol).sum())


def _model_rgb(model):
    from harness.outputs.encoding import model_color
    return model_color(model)


@pytest.mark.skipif(os.environ.get("HARNESS_SCREENSHOT") != "1",
                    reason="needs a Vulkan driver (mesa-vulkan-drivers); opt in with "
                           "HARNESS_SCREENSHOT=1")
def test_headless_screenshot_shows_the_plots_in_the_model_colours(logs, tmp_path):
    shot = tmp_path / "shot.png"
    res = subprocess.run([*CLI, "view", "logs/ok", "--screenshot", str(shot)], cwd=logs,
                         capture_output=True, text=True, timeout=180)
    assert res.returncode == 0, res.stderr
    img = _png_rgb(shot.read_bytes())
    h = img.shape[0]
    plots = img[int(0.45 * h):]
    # Curves drawn in both models' colours (hundreds of pixels each: 10 plots of a few
    # hundred pixels' width); an unloaded viewer shows empty axes (0 of either).
    for model in MODELS:
        assert _count_near(plots, _model_rgb(model)) > 500, model


def test_screenshot_without_a_vulkan_driver_says_what_to_install(logs, monkeypatch):
    """On a machine without a Vulkan driver (rerun's headless viewer needs one)
    `view --screenshot` is one line naming what is missing and how to install it, exit
    2, no traceback and no file. The loader's search is pointed at an empty directory
    so the test holds on a machine that has a driver too."""
    from harness import view
    monkeypatch.setattr(view, "VULKAN_ICD_DIRS", (str(logs / "no-icd"),))
    monkeypatch.delenv("VK_ICD_FILENAMES", raising=False)
    monkeypatch.delenv("VK_DRIVER_FILES", raising=False)
    res = run_cli("view", "logs/ok", "--screenshot", "shot.png", cwd=logs)
    assert res.returncode == 2, res.stderr
    assert res.stderr.count("\n") == 1 and "Vulkan" in res.stderr, res.stderr
    assert "mesa-vulkan-drivers" in res.stderr and "Traceback" not in res.stderr
    assert not (logs / "shot.png").exists()


# ----------------------------------------------------------------------------- a real browser
class Chromium:
    """Headless Debian chromium driven over the DevTools protocol on a pipe (fds 3 and 4,
    NUL-separated JSON): no extra package, no debugging port."""

    def __init__(self, width=1280, height=720):
        to_child_r, self._w = os.pipe()
        self._r, from_child_w = os.pipe()
        self.profile = tempfile.mkdtemp(prefix="harness-chromium-")

        def fds():     # in the child: the pipe ends at 3 and 4, whatever they were
            a = fcntl.fcntl(to_child_r, fcntl.F_DUPFD, 10)
            b = fcntl.fcntl(from_child_w, fcntl.F_DUPFD, 10)
            os.dup2(a, 3)
            os.dup2(b, 4)

        self.proc = subprocess.Popen(
            ["chromium", "--headless=new", "--remote-debugging-pipe", "--no-sandbox",
             f"--user-data-dir={self.profile}", f"--window-size={width},{height}",
             "--no-first-run", "--no-default-browser-check", "--disable-extensions",
             "--enable-unsafe-swiftshader", "--use-angle=swiftshader", "about:blank"],
            pass_fds=(3, 4), preexec_fn=fds, stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL, start_new_session=True)
        os.close(to_child_r)
        os.close(from_child_w)
        self._buf, self._id = b"", 0
        page = next(t for t in self.send("Target.getTargets")["targetInfos"]
                    if t["type"] == "page")
        self.session = self.send("Target.attachToTarget",
                                 {"targetId": page["targetId"], "flatten": True})["sessionId"]
        self.send("Emulation.setDeviceMetricsOverride", {"width": width, "height": height,
                                                         "deviceScaleFactor": 1,
                                                         "mobile": False}, page=True)

    def send(self, method, params=None, *, page=False, timeout=120.0):
        self._id += 1
        msg = {"id": self._id, "method": method, "params": params or {}}
        if page:
            msg["sessionId"] = self.session
        os.write(self._w, json.dumps(msg).encode() + b"\0")
        deadline = time.time() + timeout
        while True:
            while b"\0" not in self._buf:
                left = deadline - time.time()
                assert left > 0, f"no answer to {method}"
                if select.select([self._r], [], [], left)[0]:
                    chunk = os.read(self._r, 1 << 20)
                    assert chunk, "chromium closed the pipe"
                    self._buf += chunk
            raw, self._buf = self._buf.split(b"\0", 1)
            reply = json.loads(raw)
            if reply.get("id") == self._id:
                assert "error" not in reply, reply["error"]
                return reply["result"]

    def screenshot(self) -> np.ndarray:
        data = self.send("Page.captureScreenshot", {"format": "png"}, page=True)["data"]
        return _png_rgb(base64.b64decode(data))

    def close(self):
        try:
            self.send("Browser.close", timeout=10)
        except Exception:
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pass
        try:       # the renderer, GPU and zygote processes chromium started, in its session
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.proc.wait()
        os.close(self._w)
        os.close(self._r)
        import shutil
        shutil.rmtree(self.profile, ignore_errors=True)


def _wait_for_run(browser: Chromium, url: str, timeout: float) -> tuple[int, int]:
    """Open `url`, then poll screenshots until the run's curves show (MuJoCo's and the
    redundant model's colours); returns the last counts."""
    browser.send("Page.navigate", {"url": url}, page=True)
    deadline = time.time() + timeout
    counts = (0, 0)
    while time.time() < deadline:
        time.sleep(3)     # the web viewer (wasm, software-rendered) takes ~10-30 s here
        img = browser.screenshot()
        counts = tuple(_count_near(img, _model_rgb(m)) for m in MODELS)
        if min(counts) > 1000:
            break
    return counts


@pytest.mark.skipif(os.environ.get("HARNESS_BROWSER") != "1",
                    reason="needs Debian chromium (apt-get install chromium) and about a "
                           "minute; opt in with HARNESS_BROWSER=1")
def test_the_printed_url_shows_the_run_in_a_real_browser(logs):
    view = _View(logs, "logs/ok")
    browser = Chromium()
    try:
        # The page without the recording's address (what `view --web` used to print):
        # rerun's welcome screen. Measured here: 0 pixels in MuJoCo's red, 210 near the
        # redundant model's blue (its highlighted "Welcome" entry).
        bare = f"http://127.0.0.1:{view.port}/"
        counts = _wait_for_run(browser, bare, timeout=20)
        print("welcome screen, pixels in mujoco's / redundant's colour:", counts)
        assert counts[0] < 50, counts
        # The printed address: the run, its 3D stand and curves in both models' colours
        # (measured: about 3700 and 3500 pixels at 1280x720); 1000 is well above what the
        # welcome screen or an empty layout has, well below what the run shows.
        counts = _wait_for_run(browser, view.url, timeout=150)
        print("pixels in mujoco's / redundant's colour:", counts)
        assert min(counts) > 1000, counts
    finally:
        browser.close()
        code = view.stop()
        gone = view.wait_gone()
        view.cleanup()
    assert code == 0 and gone


@pytest.mark.parametrize("args, named", [(["--web", "--port", "65535"], "--port"),
                                         (["--web", "--port", "0"], "--port"),
                                         (["--screenshot", "x.png", "--window-size", "big"],
                                          "--window-size"),
                                         (["--case", "999999"], "--case")])
def test_view_bad_input_is_one_line_naming_the_argument(logs, args, named, monkeypatch,
                                                        capsys):
    from harness.cli import main
    monkeypatch.chdir(logs)
    assert main(["view", "logs/ok", *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and named in err, err
    assert not (logs / "x.png").exists()
