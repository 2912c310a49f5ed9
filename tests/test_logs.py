"""run.mcap and run.rrd: read back and compared with the harness's in-memory trajectories."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import rerun.chunk as rc
from mcap.reader import make_reader

from harness.mcap_log import McapLog
from harness.rerun_log import RerunLog
from harness.validate import ValidateConfig, kept_cases, run_validation
from harness.view import read_case_from_mcap
from reduced_model.params import PRESETS

P = PRESETS["quanser"]
MODELS = ("mujoco", "redundant", "linearized")


@pytest.fixture(scope="module")
def logged(tmp_path_factory):
    out = tmp_path_factory.mktemp("logs")
    config = ValidateConfig(params=P, params_label="quanser", cases=6, duration=0.4,
                            models=MODELS, chunk_size=3)
    mcap = McapLog(out / "run.mcap", P, MODELS, config.as_dict())
    rrd = RerunLog(out / "run.rrd", P, MODELS)

    def on_chunk(result, part):
        mcap.write_chunk(part)
        rrd.write_chunk(part)

    result = run_validation(config, on_chunk=on_chunk)
    kept = kept_cases(result)
    mcap.close(kept=kept, interrupted=False)
    rrd.close(kept=kept)
    return out, result


def test_mcap_channels_schemas_and_metadata(logged):
    out, result = logged
    with open(out / "run.mcap", "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        topics = {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()}
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert topics["/tf"] == "foxglove.FrameTransforms"
    assert topics["/scene"] == "foxglove.SceneUpdate"
    for case in result.kept:
        for model in MODELS:
            assert topics[f"/case{case}/{model}/joints"] == "foxglove.JointStates"
            assert topics[f"/case{case}/{model}/signals"] == "ballbeam.Signals"
    assert json.loads(metadata["configuration"]["models"]) == list(MODELS)
    assert metadata["status"]["status"] == "complete"
    for case in result.kept:
        verdict = json.loads(metadata[f"case{case}"]["mujoco~redundant"])["verdict"]
        assert verdict == result.pairs["mujoco~redundant"]["verdict"][case]


def test_mcap_series_equal_the_in_memory_trajectories(logged):
    out, result = logged
    for case, runs in result.kept.items():
        back = read_case_from_mcap(out / "run.mcap", case, list(MODELS))
        for model in MODELS:
            # JSON keeps every float64 exactly (shortest round-trip repr).
            np.testing.assert_array_equal(back[model]["t"], runs[model]["t"])
            np.testing.assert_array_equal(back[model]["z"], runs[model]["z"])
            np.testing.assert_array_equal(back[model]["e"], runs[model]["e"])


def test_rerun_entities_and_series_equal_the_in_memory_trajectories(logged):
    out, result = logged
    store = rc.RrdReader(str(out / "run.rrd")).stream().collect()
    case = sorted(result.kept)[0]
    for var, k in (("r", 0), ("theta", 2), ("alpha", 5), ("i", 4)):
        for model in MODELS:
            entity = f"/case{case}/series/{var}/{model}"
            df = store.reader(index="sim_time", contents=[entity]).to_pandas()
            values = np.concatenate(df[f"{entity}:Scalars:scalars"].to_numpy())
            np.testing.assert_array_equal(values, result.kept[case][model]["z"][:, k])
    df = store.reader(index="sim_time", contents=[f"/case{case}/stand/mujoco/ball"]).to_pandas()
    assert len(df) == len(result.kept[case]["mujoco"]["t"])
    entity = f"/case{case}/discrepancy/theta/mujoco_vs_redundant"
    df = store.reader(index="sim_time", contents=[entity]).to_pandas()
    expected = np.abs(result.kept[case]["mujoco"]["z"][:, 2] - result.kept[case]["redundant"]["z"][:, 2])
    np.testing.assert_array_equal(np.concatenate(df[f"{entity}:Scalars:scalars"].to_numpy()), expected)


def test_interrupted_run_leaves_a_valid_mcap_and_says_so(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "harness.cli", "validate", "--cases", "40", "--chunk-size", "2",
         "--workers", "1", "--duration", "0.5", "--models", "mujoco,redundant", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    partial = tmp_path / "run.partial" / "run.mcap"
    deadline = time.time() + 120
    # Wait until the first chunks are in the log, then interrupt.
    while time.time() < deadline and (not partial.exists() or partial.stat().st_size < 200_000):
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted" in err
    with open(out / "run.mcap", "rb") as fh:
        reader = make_reader(fh)
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        n = sum(1 for _ in reader.iter_messages(topics=["/tf"]))
    assert metadata["status"]["status"] == "interrupted" and n > 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] and 0 < summary["cases_finished"] < 40
    assert "interrupted" in (out / "report.md").read_text()


@pytest.mark.skipif(os.environ.get("HARNESS_SCREENSHOT") != "1",
                    reason="needs a Vulkan driver (mesa-vulkan-drivers); opt in with "
                           "HARNESS_SCREENSHOT=1")
def test_headless_screenshot(logged, tmp_path):
    out, _ = logged
    shot = tmp_path / "shot.png"
    res = subprocess.run([sys.executable, "-m", "harness.cli", "view", str(out), "--screenshot",
                          str(shot)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert shot.stat().st_size > 10_000
