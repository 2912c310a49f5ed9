"""run.mcap and run.rrd: read back and compared with the harness's in-memory trajectories."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import rerun.chunk as rc
from mcap.reader import make_reader

from harness.mechanisms import get_mechanism
from harness.outputs.kept import KeptBuffer
from harness.outputs.mcap import McapLog, read_case
from harness.outputs.rerun import RerunLog
from harness.pipeline.config import SweepConfig
from harness.pipeline.verdicts import KEEP_WORST
from harness.studies.validate import run_validation
from reduced_model.mechanisms.ballbeam import PRESETS

P = PRESETS["quanser"]
STAND = get_mechanism("ballbeam")
MODELS = ("mujoco", "redundant", "linearized")


@pytest.fixture(scope="module")
def logged(tmp_path_factory):
    out = tmp_path_factory.mktemp("logs")
    config = SweepConfig(mechanism=STAND, params=P, params_label="quanser", cases=6,
                         duration=0.4, models=MODELS, chunk_size=3)
    mcap = McapLog(out / "run.mcap", STAND, P, MODELS, config.as_dict(), config.pair_keys)
    rrd = RerunLog(out / "run.rrd", STAND, P, MODELS)

    def on_chunk(result, part):
        mcap.write_chunk(part)
        rrd.write_chunk(part)

    result = run_validation(config, on_chunk=on_chunk)
    kept = result.kept_cases()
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
        assert verdict == result.pairs["mujoco~redundant"].verdict[case]


def test_mcap_series_equal_the_in_memory_trajectories(logged):
    out, result = logged
    for case, runs in result.kept.items():
        back = read_case(out / "run.mcap", case, list(MODELS), STAND)
        for model in MODELS:
            # JSON keeps every float64 exactly (shortest round-trip repr).
            np.testing.assert_array_equal(back[model]["t"], runs[model]["t"])
            np.testing.assert_array_equal(back[model]["z"], runs[model]["z"])
            np.testing.assert_array_equal(back[model]["u"], runs[model]["u"])


def test_rerun_entities_and_series_equal_the_in_memory_trajectories(logged):
    out, result = logged
    store = rc.RrdReader(str(out / "run.rrd")).stream().collect()
    case = sorted(result.kept)[0]
    for var, k in (("r", 0), ("theta", 1), ("alpha", 2), ("i", 6)):
        for model in MODELS:
            entity = f"/case{case}/series/{var}/{model}"
            df = store.reader(index="sim_time", contents=[entity]).to_pandas()
            values = np.concatenate(df[f"{entity}:Scalars:scalars"].to_numpy())
            np.testing.assert_array_equal(values, result.kept[case][model]["z"][:, k])
    df = store.reader(index="sim_time", contents=[f"/case{case}/stand/mujoco/ball"]).to_pandas()
    assert len(df) == len(result.kept[case]["mujoco"]["t"])
    entity = f"/case{case}/discrepancy/theta/mujoco_vs_redundant"
    df = store.reader(index="sim_time", contents=[entity]).to_pandas()
    expected = np.abs(result.kept[case]["mujoco"]["z"][:, 1] - result.kept[case]["redundant"]["z"][:, 1])
    np.testing.assert_array_equal(np.concatenate(df[f"{entity}:Scalars:scalars"].to_numpy()), expected)


@pytest.mark.slow      # a process stopped mid-run, ~9 s; the quick tier stops one in test_faults
def test_interrupted_run_leaves_a_valid_mcap_and_says_so(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "harness.cli", "validate", "--cases", "40", "--chunk-size", "2",
         "--workers", "1", "--duration", "0.5", "--models", "mujoco,redundant", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    partial = tmp_path / "run.partial" / ".cases"
    deadline = time.time() + 120
    # Wait until the first chunks are through (their rows are on disk), then interrupt.
    while time.time() < deadline and len(list(partial.glob("cases-*.csv"))) < 2:
        time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted" in err
    with open(out / "run.mcap", "rb") as fh:
        reader = make_reader(fh)
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        n = sum(1 for _ in reader.iter_messages(topics=["/tf"]))
    assert metadata["status"]["status"] == "interrupted" and n > 0
    # Exactly the kept cases of the finished chunks are in it, in case order.
    kept = {c for ids in metadata["kept"].values() for c in json.loads(ids)}
    assert json.loads(metadata["status"]["cases_written"]) == sorted(kept) and kept
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] and 0 < summary["cases_finished"] < 40
    assert "interrupted" in (out / "report.md").read_text()


def _rrd_content(path) -> dict:
    """The recording's content, decoded: every entity's static components and its
    columns over sim_time; and the blueprint's views (class, name, origin, properties)."""
    reader = rc.RrdReader(str(path))
    store = reader.stream().collect()

    def plain(v):        # nested arrays -> lists; NaN -> "nan" (so that equal compares equal)
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        if isinstance(v, (np.ndarray, list, tuple)):
            return [plain(x) for x in v]
        if isinstance(v, float) and v != v:
            return "nan"
        return v.item() if isinstance(v, np.generic) else v

    def frame(index):
        df = store.reader(index=index, contents="/**").to_pandas()
        return {c: plain(list(df[c])) for c in sorted(df.columns)}

    views = []
    for bp in reader.blueprints():
        props: dict[str, dict] = {}
        for chunk in reader.stream(store=bp).to_chunks():
            path_ = str(chunk.entity_path)
            if not path_.startswith("/view/"):
                continue
            vid, _, prop = path_.removeprefix("/view/").partition("/")
            for row in chunk.to_record_batch().to_pylist():
                props.setdefault(vid, {}).update(
                    {f"{prop}.{k}": plain(v) for k, v in row.items() if ":" in k})
        # View ids are random UUIDs: compare the views' content, not their ids.
        views = sorted(json.dumps(v, sort_keys=True) for v in props.values())
    return {"static": frame(None), "sim_time": frame("sim_time"), "views": views}


@pytest.mark.slow      # three processes writing logs, ~28 s
def test_identical_runs_write_identical_logs_whatever_the_chunking(tmp_path):
    """Same seed and options, three executors/chunkings: the same run.mcap, byte for byte.

    Inline with chunks of 2 is the deterministic reproduction of a row once wrong: the first
    chunks' candidates used to be written before later chunks outranked them (cases
    [0, 1, 2, 5] against [0, 1, 5] with one chunk of 6); the pool of two makes the order
    of the chunks vary from run to run.
    """
    runs = {}
    for name, workers, chunk in (("one-chunk", 1, 6), ("inline-2", 1, 2), ("pool-2", 2, 2)):
        out = tmp_path / name
        res = subprocess.run(
            [sys.executable, "-m", "harness.cli", "validate", "--cases", "6", "--duration", "0.2",
             "--models", "mujoco,redundant", "--workers", str(workers), "--chunk-size",
             str(chunk), "--out", str(out)], capture_output=True, text=True, timeout=300)
        assert res.returncode == 0, res.stderr
        runs[name] = out
    ref = (runs["one-chunk"] / "run.mcap").read_bytes()
    with open(runs["one-chunk"] / "run.mcap", "rb") as fh:
        written = json.loads({m.name: m.metadata for m in make_reader(fh).iter_metadata()}
                             ["status"]["cases_written"])
    summary = json.loads((runs["one-chunk"] / "summary.json").read_text())
    assert written == sorted({c for ids in summary["kept_cases"].values() for c in ids})
    for name in ("inline-2", "pool-2"):
        assert (runs[name] / "run.mcap").read_bytes() == ref, name
    # run.rrd is not byte-identical, and cannot be: rerun gives every recording a random
    # id, stamps every row and chunk with a time-based id (TUIDs) and every blueprint view
    # with a random UUID, and compresses the chunks that carry them (measured: two such
    # runs, 940494 and 940393 bytes, 89 % of the bytes differing). So the decoded
    # content is compared: every entity's components at every sim_time, its static
    # components, and the blueprint's views.
    content = _rrd_content(runs["one-chunk"] / "run.rrd")
    assert content["sim_time"] and content["views"]
    for name in ("inline-2", "pool-2"):
        assert _rrd_content(runs[name] / "run.rrd") == content, name


def test_logs_hold_only_the_kept_cases_while_the_run_goes_on():
    """The logs write at close, so they hold trajectories meanwhile: only the running kept
    set (run_validation prunes the chunks' candidates in place), never every candidate."""
    config = SweepConfig(mechanism=STAND, params=P, params_label="quanser", cases=8,
                         duration=0.2, models=("mujoco", "redundant"), chunk_size=1)
    buffer, held = KeptBuffer(), []

    def on_chunk(result, part):
        buffer.add(part)
        held.append(len(buffer.cases()))

    result = run_validation(config, on_chunk=on_chunk)
    # One pair: at most its KEEP_WORST running worst and the typical case, at every step.
    assert len(held) == 8 and max(held) <= KEEP_WORST + 1
    assert buffer.cases() == set(result.kept)
    final = [case for case, _, _ in buffer.final(result.kept_cases())]
    assert final == sorted(result.kept)
