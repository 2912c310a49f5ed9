"""`harness view`: open a run's `run.rrd` in the rerun viewer (native, web, or a screenshot).

The viewer is the binary bundled with rerun-sdk (``rerun_cli/rerun``), started directly:
the ``rerun`` console script is a Python wrapper, and killing it leaves the binary
running and holding its ports. The binary runs in its own session, is told to die
with this process (Linux ``PR_SET_PDEATHSIG``), and is stopped when `view` ends,
on Ctrl-C or SIGTERM alike.

Only finished runs are shown: a ``<run>.partial`` directory (a run killed or still
going: ``harness validate`` renames it when done), a run without ``summary.json`` or
whose ``run.mcap`` lacks its closing magic did not finish, and its logs may be empty
or unreadable.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from urllib.parse import quote

import numpy as np

from reduced_model.errors import ArgumentError

from .mechanisms import DEFAULT_MECHANISM, get_mechanism
from .pipeline.store import DEFAULT_LOGS
from .pipeline.verdicts import GATED_PAIR

MCAP_MAGIC = b"\x89MCAP0\r\n"
#: Seconds to wait for the web viewer's ports, and for the headless viewer to load.
START_TIMEOUT = 30.0
LOAD_TIMEOUT = 120.0
#: The viewer's start-up notice (the address of its gRPC server) covers the top right
#: corner for a few seconds; RUST_LOG=error silences the others.
TOAST_SECONDS = 6.0


def add_parser(sub, mechanism=None) -> None:
    p = sub.add_parser("view", help="open a run in the rerun viewer")
    p.add_argument("run", nargs="?", metavar="RUN",
                   help="run directory (default: the latest finished run under logs/)")
    p.add_argument("--case", type=int, metavar="ID", help="show this kept case only")
    p.add_argument("--web", action="store_true", help="serve the web viewer on 127.0.0.1")
    p.add_argument("--port", type=int, default=9090, metavar="P",
                   help="web viewer port with --web (default 9090; the data port is P+1)")
    p.add_argument("--screenshot", metavar="FILE.png",
                   help="write a headless screenshot of the viewer and exit")
    p.add_argument("--window-size", default="1600x900", metavar="WxH",
                   help="viewer window size for --screenshot, pixels (1600x900)")


# ----------------------------------------------------------------------------- which run
def incomplete_reason(run_dir: Path) -> str | None:
    """Why `run_dir` is not a finished run, or None when it is."""
    run_dir = Path(run_dir)
    if run_dir.name.endswith(".partial"):
        return "its directory ends in .partial: the run was killed or is still going"
    if not (run_dir / "summary.json").exists():
        return "it has no summary.json: the run did not finish"
    mcap = run_dir / "run.mcap"
    if mcap.exists():
        with open(mcap, "rb") as fh:
            fh.seek(max(0, mcap.stat().st_size - len(MCAP_MAGIC)))
            if fh.read() != MCAP_MAGIC:
                return "its run.mcap is truncated: the run's writer did not finish"
    return None


def run_mechanism(run_dir: Path) -> str | None:
    """The mechanism a finished run is of (its summary.json; the Ball-and-Beam's runs,
    the default mechanism's, have no such key)."""
    try:
        return json.loads((Path(run_dir) / "summary.json").read_text()).get("mechanism",
                                                                             DEFAULT_MECHANISM)
    except (OSError, ValueError):
        return None


def latest_run(root: Path = DEFAULT_LOGS, mechanism: str = DEFAULT_MECHANISM) -> Path:
    """The newest finished run of `mechanism` under `root`; the incomplete ones are named
    on stderr."""
    runs = sorted((p.parent for p in Path(root).glob("*/run.rrd")
                   if run_mechanism(p.parent) in (mechanism, None)),
                  key=lambda d: (d / "run.rrd").stat().st_mtime, reverse=True)
    skipped = [d for d in runs if incomplete_reason(d)]
    done = [d for d in runs if d not in skipped]
    if skipped:
        print(f"harness view: skipping {len(skipped)} incomplete run"
              f"{'s' if len(skipped) > 1 else ''} (killed or still going): "
              f"{', '.join(str(d) for d in skipped)}", file=sys.stderr)
    if not done:
        flag = "" if mechanism == DEFAULT_MECHANISM else f" --mechanism {mechanism}"
        raise ArgumentError(f"no finished {mechanism} run with a run.rrd under {str(root)!r}; "
                            f"run `harness validate{flag}` first", argument="RUN")
    return done[0]


# ----------------------------------------------------------------------------- the viewer
def rerun_binary() -> str:
    """The viewer executable itself (not the `rerun` console script that wraps it)."""
    if os.environ.get("RERUN_CLI_PATH"):
        return os.environ["RERUN_CLI_PATH"]
    try:
        import rerun_cli
    except ImportError:
        raise ArgumentError("the rerun viewer (rerun-sdk) is not installed",
                            argument="RUN") from None
    found = Path(rerun_cli.__file__).with_name("rerun")
    if not found.exists():
        raise ArgumentError(f"the rerun viewer binary is missing ({found})", argument="RUN")
    return str(found)


def _die_with_parent() -> None:   # runs in the child, before exec
    try:
        import ctypes
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def start_viewer(args: list[str], *, log_level: str | None = None, **kw) -> subprocess.Popen:
    env = dict(os.environ)
    if log_level:
        env["RUST_LOG"] = log_level
    return subprocess.Popen([rerun_binary(), *args], stdin=subprocess.DEVNULL, env=env,
                            start_new_session=True,
                            preexec_fn=_die_with_parent if sys.platform == "linux" else None,
                            **kw)


def stop_viewer(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


class _Terminated(Exception):
    pass


def _raise_terminated(signum, frame):
    raise _Terminated


def _port_in_use(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return True
    return False


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_listening(proc: subprocess.Popen, ports: list[int], timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        ok = 0
        for port in ports:
            with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
                s.settimeout(0.5)
                ok += s.connect_ex(("127.0.0.1", port)) == 0
        if ok == len(ports):
            return True
        time.sleep(0.1)
    return False


def web_url(port: int) -> str:
    """The web viewer's address with the recording to open: without ``?url=`` the page
    shows rerun's welcome screen, not the run."""
    return f"http://127.0.0.1:{port}/?url=" + quote(f"rerun+http://127.0.0.1:{port + 1}/proxy",
                                                    safe="")


def _serve(proc: subprocess.Popen, ready=None) -> int:
    """Wait for the viewer to exit; stop it on Ctrl-C or SIGTERM (exit 0 then)."""
    old = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        if ready is not None and not ready():
            return 1
        return proc.wait()
    except (KeyboardInterrupt, _Terminated):
        return 0
    finally:
        stop_viewer(proc)
        signal.signal(signal.SIGTERM, old)


#: Where the Vulkan loader finds drivers (ICD manifests).
VULKAN_ICD_DIRS = ("/usr/share/vulkan/icd.d", "/etc/vulkan/icd.d", "/usr/local/share/vulkan/icd.d")
_NO_VULKAN = ("the headless viewer renders with Vulkan and this machine has no Vulkan driver "
              "(no ICD manifest under {dirs}); install one (Debian: apt-get install "
              "mesa-vulkan-drivers) or open the run without --screenshot")


def vulkan_available() -> bool:
    """A Vulkan driver the loader would find (an ICD manifest, or VK_ICD_FILENAMES)."""
    if os.environ.get("VK_ICD_FILENAMES") or os.environ.get("VK_DRIVER_FILES"):
        return True
    return any(Path(d).is_dir() and any(Path(d).glob("*.json")) for d in VULKAN_ICD_DIRS)


def _screenshot(files: list[str], out: str, window: str, at: float | None) -> int:
    if not vulkan_available():
        raise ArgumentError(_NO_VULKAN.format(dirs=", ".join(VULKAN_ICD_DIRS)),
                            argument="--screenshot")
    try:
        from rerun.experimental import ViewerClient
    except ImportError:          # older or newer SDK: the viewer's own (timing-sensitive) shot
        proc = start_viewer([*files, "--headless", "--renderer", "vulkan", "--window-size",
                             window, "--screenshot-to", out], log_level="error",
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            _, err = proc.communicate(timeout=LOAD_TIMEOUT)
        finally:
            stop_viewer(proc)
        return 0 if proc.returncode == 0 and Path(out).exists() else _shot_failed(err)
    port = _free_port()
    proc = start_viewer(["--headless", "--renderer", "vulkan", "--window-size", window,
                         "--port", str(port), "--bind", "127.0.0.1", "--hide-welcome-screen"],
                        log_level="error",   # no info/warning pop-ups over the views
                        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    old = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        if not _wait_listening(proc, [port], START_TIMEOUT):
            return _shot_failed(proc.stderr.read() if proc.poll() is not None else "")
        client = ViewerClient(f"rerun+http://127.0.0.1:{port}/proxy")
        client.open(files)
        deadline = time.monotonic() + LOAD_TIMEOUT
        while True:      # until everything has arrived (a recording first shows up empty)
            state = client.get_state()
            if (not state.loading and state.recordings
                    and all(r.timelines for r in state.recordings)):
                break
            if time.monotonic() > deadline:
                print("harness view: the viewer did not finish loading", file=sys.stderr)
                return 1
            time.sleep(0.2)
        for view in state.views:
            for rep in view.reports:
                print(f"harness view: view {view.name!r}: {rep.severity}: {rep.summary}",
                      file=sys.stderr)
        if at is not None:
            client.set_time("sim_time", duration=at, play_state="paused")
        time.sleep(TOAST_SECONDS)
        Path(out).write_bytes(client.take_screenshot())
        return 0
    except (KeyboardInterrupt, _Terminated):
        return 130
    except ConnectionError as exc:
        # The viewer died under us (typically: it found no usable GPU device).
        raise ArgumentError(f"the headless viewer stopped ({exc}); it needs a working Vulkan "
                            "driver (Debian: apt-get install mesa-vulkan-drivers)",
                            argument="--screenshot") from None
    finally:
        stop_viewer(proc)
        signal.signal(signal.SIGTERM, old)


def _shot_failed(err: str) -> int:
    print((err or "")[-2000:], file=sys.stderr)
    print("harness view: the headless viewer failed; it needs a Vulkan driver "
          "(Debian: apt-get install mesa-vulkan-drivers)", file=sys.stderr)
    return 1


def view_case(run_dir: Path, case: int, models: list[str], groups: list[str], dest: Path,
              mechanism) -> float:
    """Re-log kept case `case` of the run in `run_dir` from its run.mcap into a recording of
    its own at `dest`, with a blueprint fitted to it; returns the time a screenshot should
    show (where a reduced model differs most from MuJoCo in the ranking variable)."""
    from . import parameters
    from .outputs.mcap import case_metrics_from, read_case
    from .outputs.rerun import RerunLog
    params = parameters.load(mechanism, run_dir / "params.toml")
    try:
        trajectories = read_case(run_dir / "run.mcap", case, models, mechanism)
    except ValueError as exc:
        raise ArgumentError(str(exc), argument="--case") from None
    log = RerunLog(dest, mechanism, params, models)
    log.write_case(case, trajectories, case_metrics_from(run_dir / "run.mcap", case), groups)
    log.close(kept={})
    k = mechanism.column[mechanism.worst_by]
    mj = trajectories.get("mujoco")
    t = next(iter(trajectories.values()))["t"]
    best, when = -1.0, float(t[len(t) // 2])
    for model, tr in trajectories.items():
        if mj is None or model == "mujoco":
            continue
        d = np.abs(tr["z"][:, k] - mj["z"][:, k])
        if np.isfinite(d).any() and np.nanmax(d) > best:
            best, when = float(np.nanmax(d)), float(t[int(np.nanargmax(d))])
    return when


def _configured(name: str, summary: dict):
    """The run's mechanism with the model options it ran with (None: not registered here)."""
    try:
        mechanism = get_mechanism(name)
    except ValueError:
        return None
    cfg = summary.get("configuration", {})
    options = {o.name: cfg[o.name] for o in mechanism.model.options if o.name in cfg}
    return mechanism.configured(options) if options else mechanism


def run(args, mechanism=None) -> int:
    if args.web and not 1 <= args.port <= 65534:
        raise ArgumentError(f"{args.port}: must be 1..65534 (the data port is P+1)",
                            argument="--port")
    w, _, h = args.window_size.partition("x")
    if not (w.isdigit() and h.isdigit() and int(w) >= 320 and int(h) >= 240):
        raise ArgumentError(f"{args.window_size!r}: must be WxH, at least 320x240",
                            argument="--window-size")
    if args.run:
        run_dir = Path(args.run)
        if not run_dir.is_dir():
            raise ArgumentError(f"{str(run_dir)!r} is not a directory", argument="RUN")
        reason = incomplete_reason(run_dir)
        if reason:
            raise ArgumentError(f"{str(run_dir)!r} is an incomplete run ({reason}); nothing "
                                "to show", argument="RUN")
    else:
        run_dir = latest_run(mechanism=getattr(args, "mechanism", None) or DEFAULT_MECHANISM)
    rrd = run_dir / "run.rrd"
    if not rrd.exists():
        raise ArgumentError(f"{str(run_dir)!r} has no run.rrd (run with --no-logs?)",
                            argument="RUN")
    summary = json.loads((run_dir / "summary.json").read_text())
    kept_groups = summary.get("kept_cases", {})
    kept = sorted({c for ids in kept_groups.values() for c in ids})
    models = summary.get("configuration", {}).get("models", ["mujoco", "redundant"])
    name = run_mechanism(run_dir)
    run_mech = _configured(name, summary)
    if args.screenshot and args.case is None and kept and run_mech is not None:
        # The worst MuJoCo/redundant case, unless one is asked for.
        args.case = kept_groups.get(f"worst {GATED_PAIR}", kept)[0]
    if run_mech is None and args.case is not None:
        raise ArgumentError(f"{args.case}: the run's mechanism {name!r} is not registered here "
                            "(pass its --plugin), so its cases cannot be re-logged; the run "
                            "opens whole without --case", argument="--case")
    files = [str(rrd)]
    at = None
    with tempfile.TemporaryDirectory(prefix="harness-view-") as tmp:
        if args.case is not None:
            if args.case not in kept:
                raise ArgumentError(f"{args.case}: not a kept case of this run; kept: "
                                    f"{', '.join(map(str, kept)) or 'none'}", argument="--case")
            # One case, re-logged from run.mcap, with a blueprint fitted to it.
            small = Path(tmp) / f"case{args.case}.rrd"
            groups = [g for g, ids in kept_groups.items() if args.case in ids]
            at = view_case(run_dir, args.case, models, groups, small, run_mech)
            files = [str(small)]
        if args.screenshot:
            code = _screenshot(files, args.screenshot, args.window_size, at)
            if code == 0:
                print(f"screenshot written to {args.screenshot}")
            return code
        if args.web:
            for port in (args.port, args.port + 1):
                if _port_in_use(port):
                    raise ArgumentError(f"port {port} on 127.0.0.1 is in use (another "
                                        "viewer?); choose another with --port",
                                        argument="--port")
            proc = start_viewer([*files, "--serve-web", "--bind", "127.0.0.1",
                                 "--web-viewer-port", str(args.port),
                                 "--port", str(args.port + 1)],
                                # Its info lines name the address without the recording's.
                                log_level=os.environ.get("RUST_LOG", "warn"))

            def ready() -> bool:
                if not _wait_listening(proc, [args.port, args.port + 1], START_TIMEOUT):
                    print("harness view: the web viewer did not start", file=sys.stderr)
                    return False
                print(f"serving {run_dir} in the rerun web viewer: open {web_url(args.port)} "
                      "(Ctrl-C stops)", flush=True)
                return True
            return _serve(proc, ready)
        return _serve(start_viewer([*files, "--bind", "127.0.0.1"]))
