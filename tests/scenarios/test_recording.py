"""The recording file: exact round trip, atomic writes, foreign files refused."""

from __future__ import annotations

import json
import os

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from scenarios.mission import MissionSpec, simulate
from scenarios.recording import Recording, time_base


class Blip:
    name, kind = "blip", "test"

    def intensity(self, t):
        return 1.0 if 2.0 <= t < 4.0 else 0.0

    def apply(self, effects, level):
        effects.gnss_cn0_suppression_db = 40.0  # lose the fix: NaN in the file

    def window(self):
        return {"name": "blip", "kind": "test", "start": 2.0, "end": 4.0, "profile": "abrupt"}


@pytest.fixture(scope="module")
def rec():
    return simulate(
        MissionSpec(duration_s=8.0),
        7,
        faults=[Blip()],
        scenario={"name": "unit", "mission": {"duration_s": 8.0}},
    )


def test_round_trip_preserves_every_value_and_the_metadata(rec, tmp_path):
    assert np.isnan(rec.data).any()  # the NaN path is exercised
    path = rec.write(tmp_path / "m.parquet")
    back = Recording.read(path)
    assert back.data.tobytes() == rec.data.tobytes()
    assert back.t.tobytes() == rec.t.tobytes()
    assert np.array_equal(back.label, rec.label) and back.label.dtype == np.int8
    assert back.fault == rec.fault and "blip" in back.fault
    assert back.channels == rec.channels
    meta = back.meta
    assert meta["scenario"] == {"name": "unit", "mission": {"duration_s": 8.0}}
    assert meta["seed"] == 7 and meta["sample_rate_hz"] == 50.0
    assert meta["faults"] == [Blip().window()]
    assert meta["format_version"] == 1 and meta["package_version"]
    assert {"reached", "total"} <= set(meta["waypoints"])
    assert meta["robot"]["motor"]["torque_constant"] > 0
    assert json.loads(json.dumps(rec.meta)) == {k: v for k, v in meta.items() if k in rec.meta}


def test_parquet_layout_follows_the_design(rec, tmp_path):
    path = rec.write(tmp_path / "m.parquet")
    table = pq.read_table(path)
    assert table.column_names == ["t", *rec.channels, "label", "fault"]
    assert table.schema.field("t").type == pa.float64()
    assert table.schema.field("label").type == pa.int8()
    assert table.schema.field("fault").type == pa.string()
    assert all(table.schema.field(c).type == pa.float64() for c in rec.channels)
    meta = json.loads(table.schema.metadata[b"faultbed"])
    units = {c["name"]: c["unit"] for c in meta["channels"]}
    assert units["battery.voltage"] == "V" and units["gnss.cn0"] == "dB-Hz"
    assert {c["name"] for c in meta["channels"] if c["may_be_nan"]} >= {"gnss.east"}


def test_write_is_atomic_and_errors_name_the_path(rec, tmp_path):
    path = tmp_path / "a.parquet"
    rec.write(path)
    assert sorted(os.listdir(tmp_path)) == ["a.parquet"]  # no temp file left
    with pytest.raises(OSError, match=r"nowhere"):
        rec.write(tmp_path / "nowhere" / "b.parquet")
    bad = Recording(rec.t, rec.data, rec.channels, rec.label, rec.fault, {"x": object()})
    with pytest.raises(ValueError, match=r"a.parquet"):
        bad.write(path)
    assert Recording.read(path).data.tobytes() == rec.data.tobytes()  # old file intact


def _plain_parquet(path, metadata=None):
    table = pa.table({"t": time_base(3), "x": np.zeros(3)})
    if metadata is not None:
        table = table.replace_schema_metadata(metadata)
    pq.write_table(table, path)


def test_foreign_and_corrupt_files_are_refused(rec, tmp_path):
    missing = tmp_path / "missing.parquet"
    with pytest.raises(OSError, match=r"missing.parquet"):
        Recording.read(missing)
    junk = tmp_path / "junk.parquet"
    junk.write_bytes(b"definitely not parquet")
    with pytest.raises(ValueError, match=r"junk.parquet"):
        Recording.read(junk)
    plain = tmp_path / "plain.parquet"
    _plain_parquet(plain)
    with pytest.raises(ValueError, match=r"plain.parquet: not a faultbed recording"):
        Recording.read(plain)
    other = tmp_path / "other.parquet"
    _plain_parquet(other, {b"faultbed": b'{"format": "something-else"}'})
    with pytest.raises(ValueError, match=r"other.parquet"):
        Recording.read(other)
    garbled = tmp_path / "garbled.parquet"
    _plain_parquet(garbled, {b"faultbed": b"{not json"})
    with pytest.raises(ValueError, match=r"garbled.parquet"):
        Recording.read(garbled)
    good = rec.write(tmp_path / "good.parquet")
    cut = tmp_path / "cut.parquet"
    cut.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(ValueError, match=r"cut.parquet"):
        Recording.read(cut)


def test_newer_format_and_mismatched_columns_are_refused(rec, tmp_path):
    newer = Recording(
        rec.t, rec.data, rec.channels, rec.label, rec.fault, {**rec.meta, "format_version": 99}
    )
    path = newer.write(tmp_path / "newer.parquet")
    with pytest.raises(ValueError, match=r"newer.parquet.*version 99"):
        Recording.read(path)
    meta = {**rec.meta, "channels": rec.meta["channels"][:-1]}
    path = Recording(rec.t, rec.data, rec.channels, rec.label, rec.fault, meta).write(
        tmp_path / "short.parquet"
    )
    with pytest.raises(ValueError, match=r"short.parquet"):
        Recording.read(path)


def test_unknown_channel_is_named(rec):
    with pytest.raises(ValueError, match=r"wheel.xx.speed"):
        rec.channel("wheel.xx.speed")
