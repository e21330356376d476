"""Bounded reading of recordings and the step log of `faultbed online`."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from faultbed.detector.evaluation.streams import RecordingStream
from faultbed.detector.online.steplog import StepLog
from faultbed.scenarios.recording import Recording, time_base

from tests.scenarios.test_recording import _rewrite, good, rec, write_as_version_1  # noqa: F401 (fixtures)


def write(path, n, seed, names=("x", "a", "b", "c")):
    rng = np.random.default_rng(seed)
    data = rng.normal(size=(n, len(names)))
    label = (np.arange(n) % 97 > 80).astype(np.int8)
    return Recording(time_base(n), data, list(names), label, ["f" if v else "" for v in label],
                     {}).write(path)  # fmt: skip


@pytest.mark.exact
@pytest.mark.parametrize(
    ("start", "size"), [(0, 1000), (0, 7), (1234, 5000), (2999, 64), (0, 9999)]
)
def test_batches_are_the_concatenated_recordings(tmp_path, start, size) -> None:
    paths = [write(tmp_path / "r0.parquet", 1500, 0), write(tmp_path / "r1.parquet", 2100, 1)]
    stream = RecordingStream(paths, ("c", "a"))
    recs = [Recording.read(p) for p in paths]
    whole = np.concatenate([r.data[:, [3, 1]] for r in recs])
    label = np.concatenate([r.label for r in recs])
    blocks = list(stream.batches(start, size))
    assert stream.n == 3600 and [b["label"].size for b in blocks[:-1]] == [size] * (len(blocks) - 1)
    got = np.concatenate([b["data"] for b in blocks])
    assert got.tobytes() == whole[start:].tobytes()
    assert np.array_equal(np.concatenate([b["label"] for b in blocks]), label[start:])
    assert np.array_equal(stream.first_channel, np.concatenate([r.data[:, 0] for r in recs]))


def rewrite(path, out, **columns):
    """The recording at ``path`` with some columns replaced (its metadata kept)."""
    table = pq.read_table(path)
    for name, values in columns.items():
        i = table.column_names.index(name)
        table = table.set_column(i, name, pa.array(values, type=table.schema.field(name).type))
    pq.write_table(table, out)
    return out


def test_bad_recordings_are_refused_with_the_file_named(tmp_path) -> None:
    ok = write(tmp_path / "ok.parquet", 400, 0)
    label = Recording.read(ok).label.copy()
    cases = []
    seven = label.copy()
    seven[10] = 7
    cases.append((rewrite(ok, tmp_path / "seven.parquet", label=seven), "row 10 holds 7"))
    fault = ["" for _ in label]  # labels say faulty, the fault column says none
    cases.append((rewrite(ok, tmp_path / "mismatch.parquet", fault=fault), "disagree at row"))
    t = time_base(400)
    t[5] += 1e-9
    cases.append((rewrite(ok, tmp_path / "time.parquet", t=t), "exact 50 Hz time base"))
    (tmp_path / "junk.parquet").write_bytes(b"nope")
    cases.append((tmp_path / "junk.parquet", "not a readable Parquet file"))
    pq.write_table(pa.table({"t": [0.0]}), tmp_path / "foreign.parquet")
    cases.append((tmp_path / "foreign.parquet", "not a faultbed recording"))
    cases.append((write(tmp_path / "zero.parquet", 0, 0), "recording has no rows"))
    cases.append((write(tmp_path / "other.parquet", 50, 0, ("x", "a")), "no channel 'c'"))
    for path, message in cases:
        with pytest.raises(ValueError) as exc:
            RecordingStream([ok, path], ("a", "c"))
        assert str(exc.value).startswith(str(path)) and message in str(exc.value), exc.value
    with pytest.raises(OSError, match=r"missing\.parquet: no such file"):
        RecordingStream([tmp_path / "missing.parquet"], ("a",))


def test_step_log_appends_truncates_and_refuses_a_short_file(tmp_path) -> None:
    log = StepLog(tmp_path / "steps.bin")
    n = 1000
    score = np.linspace(0, 1, n)
    log.append(score, score * 2, score > 0.5, (score > 0.9).astype(np.int8))
    log.sync()
    assert len(log) == n and np.array_equal(log.column("score"), score)
    log.truncate(600)
    log.append(score[:10], score[:10], np.zeros(10, bool), np.zeros(10, np.int8))
    assert len(log) == 610 and np.array_equal(log.read(595, 605)["score"][:5], score[595:600])
    with pytest.raises(ValueError, match="holds 610 steps, the checkpoint needs 700"):
        log.truncate(700)
    log.close()


@pytest.mark.exact
def test_a_version_1_file_streams_as_recording_read_converts_it(rec, tmp_path, good) -> None:  # noqa: F811
    fix = rec.channel("gnss.fix")
    assert (fix == 0).any()
    path = write_as_version_1(rec, good, tmp_path / "v1.parquet")
    chans = ("wheel.fl.speed", "gnss.hdop")
    got = np.concatenate([b["data"] for b in RecordingStream([path], chans).batches(0, 333)])
    ref = Recording.read(path)
    want = ref.data[:, [ref.channels.index(c) for c in chans]]
    assert np.isnan(got[:, 1]).sum() == int((fix == 0).sum())
    assert got.tobytes() == want.tobytes()  # NaN where no fix, as Recording.read converts


@pytest.mark.parametrize("window", [1, 5, 100])
def test_vus_inputs_are_the_scored_steps_by_the_one_warm_up_rule(tmp_path, window, monkeypatch):
    from faultbed.detector.evaluation.streams import scored_steps
    from faultbed.detector.online import session

    monkeypatch.setattr(session, "SCORE_ROWS", 64)  # blocks cut missions and runs of NaN
    sizes = [3, 150, 40, 401, 97]  # one mission shorter than the window, blocks across seams
    n = sum(sizes)
    rng = np.random.default_rng(window)
    score = rng.random(n)
    score[rng.random(n) < 0.1] = np.nan  # steps whose features were not finite
    label = (rng.random(n) < 0.3).astype(np.int8)
    asked = rng.random(n) < 0.05
    log = StepLog(tmp_path / "steps.bin")
    log.append(score, rng.random(n), asked, label)
    lab_s, sc_s, counts = session.vus_inputs(log, sizes, window)
    log.close()
    scored = scored_steps(sizes, window) & np.isfinite(score)  # the rule, on whole arrays
    assert lab_s.dtype == np.int8 and sc_s.dtype == np.float64
    assert np.array_equal(lab_s, label[scored]) and np.array_equal(sc_s, score[scored])
    assert counts == {
        "scored": int(scored.sum()),
        "asked": int(asked.sum()),
        "positive": int(label.sum()),
    }
    assert counts["positive"] / n == float(label.mean())  # the summary's anomaly ratio


def test_reading_holds_one_column_at_a_time_not_a_row_group(tmp_path) -> None:
    # One row group of 100,000 rows x 20 channels (16 MB decoded), as Recording.write
    # writes a simulated mission: reading all its channels together held every column
    # chunk of the row group in pyarrow's memory, however small the batches.
    names = tuple(f"c{i}" for i in range(20))
    path = write(tmp_path / "long.parquet", 100_000, 3, names)
    assert pq.ParquetFile(path).metadata.num_row_groups == 1
    stream = RecordingStream([path], names)
    most = 0
    got = 0
    for block in stream.batches(0, 5000):
        most = max(most, pa.total_allocated_bytes())
        got += block["label"].size
    assert got == 100_000
    assert most < 6 * 2**20, f"pyarrow held {most / 2**20:.1f} MB while streaming"


def test_per_mission_rows_land_in_stream_order_and_a_short_result_is_refused() -> None:
    from faultbed.detector.evaluation.streams import MissionSpan, SeedStream

    faulty = [np.arange(6.0).reshape(3, 2), np.arange(10.0, 18.0).reshape(4, 2)]
    twin = [m + 100 for m in faulty]
    spans = [MissionSpan("a", 0, 3, "power_drain"), MissionSpan("b", 3, 7, "overload")]
    st = SeedStream(faulty, twin, np.zeros(7, np.int8), spans, 2)
    got = st.per_mission(lambda x: (2 * x).astype(np.float32))
    assert got.dtype == np.float32
    assert np.array_equal(got, np.concatenate([2 * m for m in faulty]))
    assert np.array_equal(
        st.per_mission(lambda x: x[:, :1], "twin")[:, 0], np.r_[twin[0][:, 0], twin[1][:, 0]]
    )
    with pytest.raises(ValueError, match=r"mission of 4 steps"):
        st.per_mission(lambda x: x[:3])
