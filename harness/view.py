"""`harness view`: open a run's `run.rrd` in the rerun viewer (native, web, or a screenshot)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from .options import CLIError
import numpy as np

from .rerun_log import APP_ID, blueprint

DEFAULT_LOGS = Path("logs")


def add_parser(sub) -> None:
    p = sub.add_parser("view", help="open a run in the rerun viewer")
    p.add_argument("run", nargs="?", metavar="RUN",
                   help="run directory (default: the latest under logs/)")
    p.add_argument("--case", type=int, metavar="ID", help="show this kept case only")
    p.add_argument("--web", action="store_true", help="serve the web viewer on 127.0.0.1")
    p.add_argument("--port", type=int, default=9090, metavar="P",
                   help="web viewer port with --web (default 9090; the data port is P+1)")
    p.add_argument("--screenshot", metavar="FILE.png",
                   help="write a headless screenshot of the viewer and exit")
    p.add_argument("--window-size", default="1600x900", metavar="WxH")


def latest_run(root: Path = DEFAULT_LOGS) -> Path:
    runs = sorted((p for p in root.glob("*/run.rrd")), key=lambda p: p.stat().st_mtime)
    if not runs:
        raise CLIError("RUN", f"no run with a run.rrd under {str(root)!r}; run "
                              "`harness validate` first")
    return runs[-1].parent


def read_case_from_mcap(path: Path, case: int, models: list[str]) -> dict:
    """model -> {t, z (nsample x 6), e, residual} of one case, from its signal channels."""
    from mcap.reader import make_reader
    topics = {f"/case{case}/{m}/signals": m for m in models}
    rows: dict[str, list] = {m: [] for m in models}
    with open(path, "rb") as fh:
        for _schema, channel, message in make_reader(fh).iter_messages(topics=list(topics)):
            rows[topics[channel.topic]].append(json.loads(message.data))
    out = {}
    for model, msgs in rows.items():
        if not msgs:
            raise CLIError("--case", f"{case}: no signals of model {model!r} in {str(path)!r}")
        msgs.sort(key=lambda m: m["t"])
        out[model] = {
            "t": np.array([m["t"] for m in msgs]),
            "z": np.array([[m["r"], m["r_dot"], m["theta"], m["theta_dot"], m["i"], m["alpha"]]
                           for m in msgs]),
            "e": np.array([m["e"] for m in msgs]),
            "residual": np.array([m["residual"] for m in msgs])}
    return out


def _one_case_recording(run_dir: Path, case: int, models: list[str], dest: Path) -> None:
    from reduced_model.params import load_parameters
    from .rerun_log import RerunLog
    params = load_parameters(run_dir / "params.toml")
    log = RerunLog(dest, params, models)
    log.write_case(case, read_case_from_mcap(run_dir / "run.mcap", case, models))
    log.close(kept={"shown": [case]})


def _rerun_binary() -> str:
    found = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    if not Path(found).exists():
        raise CLIError("RUN", "the rerun viewer (rerun-sdk) is not installed")
    return found


def run(args) -> int:
    run_dir = Path(args.run) if args.run else latest_run()
    rrd = run_dir / "run.rrd"
    if not rrd.exists():
        raise CLIError("RUN", f"{str(run_dir)!r} has no run.rrd")
    files = [str(rrd)]
    summary = json.loads((run_dir / "summary.json").read_text()) \
        if (run_dir / "summary.json").exists() else {}
    tmp = tempfile.mkdtemp(prefix="harness-view-")
    kept_groups = summary.get("kept_cases", {})
    kept = sorted({c for ids in kept_groups.values() for c in ids})
    models = summary.get("configuration", {}).get("models", ["mujoco", "redundant"])
    if args.screenshot and args.case is None and kept:
        # The worst MuJoCo/redundant case, unless one is asked for.
        args.case = kept_groups.get("worst mujoco~redundant", kept)[0]
    if args.case is not None:
        if args.case not in kept:
            raise CLIError("--case", f"{args.case}: not a kept case of this run; kept: "
                                     f"{', '.join(map(str, kept)) or 'none'}")
        bp = Path(tmp) / f"case{args.case}.rbl"
        blueprint([args.case], models).save(APP_ID, str(bp))
        if args.screenshot:
            # The headless viewer takes its screenshot before a recording of a few MB has
            # loaded; give it one case, re-logged from run.mcap into a small recording.
            small = Path(tmp) / f"case{args.case}.rrd"
            _one_case_recording(run_dir, args.case, models, small)
            files = [str(small)]
        files.append(str(bp))
    cmd = [_rerun_binary(), *files]
    if args.screenshot:
        cmd += ["--headless", "--renderer", "vulkan", "--window-size", args.window_size,
                "--screenshot-to", args.screenshot]
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        if res.returncode != 0 or not Path(args.screenshot).exists():
            print(res.stderr[-2000:], file=sys.stderr)
            print("harness view: the headless viewer failed; it needs a Vulkan driver "
                  "(Debian: apt-get install mesa-vulkan-drivers)", file=sys.stderr)
            return 1
        print(f"screenshot written to {args.screenshot}")
        return 0
    if args.web:
        cmd += ["--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", str(args.port),
                "--port", str(args.port + 1)]
        print(f"serving the rerun web viewer on http://127.0.0.1:{args.port} (Ctrl-C stops)")
    try:
        return subprocess.call(cmd)
    except KeyboardInterrupt:
        return 0
