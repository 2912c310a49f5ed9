"""One kept case of a Ball-and-Beam run as a recording of its own (`harness view
--case N`), re-logged from the run's run.mcap with a blueprint fitted to it: the
stand's :attr:`~harness.mechanisms.base.Mechanism.view_case` hook."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ...options import CLIError

__all__ = ["view_case", "read_case_from_mcap", "screenshot_time"]


def view_case(run_dir: Path, case: int, models: list[str], groups: list[str],
              dest: Path) -> float:
    """Write case `case` of the run in `run_dir` (kept as `groups`) to `dest`; returns
    the time a screenshot should show (where the reduced models differ most)."""
    return screenshot_time(_one_case_recording(run_dir, case, models, groups, dest))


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


def _case_metrics_from_mcap(path: Path, case: int) -> dict:
    from mcap.reader import make_reader
    with open(path, "rb") as fh:
        for m in make_reader(fh).iter_metadata():
            if m.name == f"case{case}":
                return {k: json.loads(v) for k, v in m.metadata.items()}
    return {}


def _one_case_recording(run_dir: Path, case: int, models: list[str], groups: list[str],
                        dest: Path) -> dict:
    """A recording of one kept case, re-logged from run.mcap (its blueprint fitted to it);
    returns the case's trajectories."""
    from reduced_model.params import load_parameters

    from .rerun_log import RerunLog
    params = load_parameters(run_dir / "params.toml")
    trajectories = read_case_from_mcap(run_dir / "run.mcap", case, models)
    log = RerunLog(dest, params, models)
    log.write_case(case, trajectories, _case_metrics_from_mcap(run_dir / "run.mcap", case),
                   groups)
    log.close(kept={})
    return trajectories


def screenshot_time(trajectories: dict) -> float:
    """When the reduced models differ most from MuJoCo in theta (the middle if none)."""
    mj = trajectories.get("mujoco")
    t = next(iter(trajectories.values()))["t"]
    best, when = -1.0, float(t[len(t) // 2])
    for model, tr in trajectories.items():
        if mj is None or model == "mujoco":
            continue
        d = np.abs(tr["z"][:, 2] - mj["z"][:, 2])
        if np.isfinite(d).any() and np.nanmax(d) > best:
            best, when = float(np.nanmax(d)), float(t[int(np.nanargmax(d))])
    return when
