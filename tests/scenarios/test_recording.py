"""The recording file: exact round trip, atomic writes, foreign files refused."""

from __future__ import annotations

import json
import os
import re

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from faultbed.scenarios.mission import MissionSpec, simulate
from faultbed.scenarios.recording import Recording, time_base
from faultbed.scenarios.recording_schema import FORMAT_VERSION
from faultbed.sim.channels import CHANNELS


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


@pytest.mark.exact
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
    assert meta["format_version"] == FORMAT_VERSION == 2 and meta["package_version"]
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


@pytest.mark.exact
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


@pytest.mark.exact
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


def _rewrite(src, dst, meta=None, columns=None, raw=None):
    """Copy the recording ``src`` to ``dst`` with its metadata and columns changed."""
    table = pq.read_table(src)
    doc = json.loads(table.schema.metadata[b"faultbed"])
    if meta is not None:
        doc = meta(doc)
    cols = {n: table.column(n) for n in table.column_names}
    if columns is not None:
        cols = columns(cols)
    text = raw if raw is not None else json.dumps(doc).encode()
    pq.write_table(pa.table(cols).replace_schema_metadata({b"faultbed": text}), dst)
    return dst


@pytest.fixture
def good(rec, tmp_path):
    return rec.write(tmp_path / "good.parquet")


def _set(key, value):
    return lambda d: {**d, key: value}


def _drop(key):
    return lambda d: {k: v for k, v in d.items() if k != key}


BAD_META = [
    ("newer", _set("format_version", 99), r"version 99 is newer.*upgrade faultbed"),
    ("zero", _set("format_version", 0), r"'format_version': expected an integer >= 1, got 0"),
    ("str_version", _set("format_version", "2"), r"'format_version'.*got '2'"),
    ("no_version", _drop("format_version"), r"'format_version': missing"),
    ("null_rate", _set("sample_rate_hz", None), r"'sample_rate_hz': expected a rate in"),
    ("neg_rate", _set("sample_rate_hz", -50.0), r"'sample_rate_hz'"),
    ("bool_rate", _set("sample_rate_hz", True), r"'sample_rate_hz'"),
    ("huge_rate", _set("sample_rate_hz", 10**400), r"'sample_rate_hz': expected a rate in"),
    ("no_rate", _drop("sample_rate_hz"), r"'sample_rate_hz': missing"),
    ("faults_dict", _set("faults", {"a": 1}), r"'faults': expected a list of fault windows"),
    ("faults_ints", _set("faults", [1, 2]), r"'faults\[0\]': expected a fault window"),
    (
        "fault_no_end",
        _set("faults", [{"name": "a", "kind": "b", "start": 1.0}]),
        r"'faults\[0\].end': missing",
    ),
    (
        "fault_back",
        _set("faults", [{"name": "a", "kind": "b", "start": 3.0, "end": 1.0}]),
        r"'faults\[0\].end': expected a finite number >= start \(3\), got 1.0",
    ),
    (
        "fault_str_start",
        _set("faults", [{"name": "a", "kind": "b", "start": "x", "end": 1}]),
        r"'faults\[0\].start'",
    ),
    ("channels_str", _set("channels", "all"), r"'channels': expected a list"),
    ("channel_int", lambda d: {**d, "channels": [7, *d["channels"][1:]]}, r"'channels\[0\]'"),
    (
        "unit_int",
        lambda d: {**d, "channels": [{**d["channels"][0], "unit": 3}, *d["channels"][1:]]},
        r"'channels\[0\].unit'",
    ),
    ("seed_neg", _set("seed", -1), r"'seed': expected a non-negative integer"),
    ("waypoints_list", _set("waypoints", [1, 2]), r"'waypoints': expected a JSON object"),
    ("start_list", _set("start", []), r"'start'"),
    ("reached_str", _set("waypoints", {"reached": "all", "total": 2}), r"'waypoints.reached'"),
    ("not_dict", lambda d: [d], r"metadata: expected a JSON object, got list"),
    ("other_format", _set("format", "x"), r"not a faultbed recording"),
]


@pytest.mark.parametrize(("name", "change", "message"), BAD_META, ids=[b[0] for b in BAD_META])
def test_malformed_metadata_gets_one_error_naming_file_and_key(
    good, tmp_path, name, change, message
):
    path = _rewrite(good, tmp_path / f"{name}.parquet", meta=change)
    with pytest.raises(ValueError, match=rf"^{re.escape(str(path))}: .*{message}") as err:
        Recording.read(path)
    assert "\n" not in str(err.value)
    assert str(err.value).startswith(str(path))


def test_labels_outside_0_1_and_label_fault_mismatch_name_the_row(good, tmp_path):
    def relabel(values):
        return lambda c: {**c, "label": pa.array(values, type=pa.int8())}

    n = pq.read_metadata(good).num_rows
    lab = pq.read_table(good).column("label").to_numpy().copy()
    first_fault = int(np.flatnonzero(lab)[0])
    seven = lab.copy()
    seven[5] = 7
    path = _rewrite(good, tmp_path / "seven.parquet", columns=relabel(seven))
    with pytest.raises(ValueError, match=r"seven.parquet: column 'label': row 5 holds 7"):
        Recording.read(path)
    minus = lab.copy()
    minus[n - 1] = -1
    path = _rewrite(good, tmp_path / "minus.parquet", columns=relabel(minus))
    with pytest.raises(ValueError, match=rf"row {n - 1} holds -1, expected 0 or 1"):
        Recording.read(path)
    # label 0 where a fault is named
    cleared = lab.copy()
    cleared[first_fault] = 0
    path = _rewrite(good, tmp_path / "cleared.parquet", columns=relabel(cleared))
    with pytest.raises(ValueError, match=rf"cleared.parquet: .*disagree at row {first_fault} "):
        Recording.read(path)
    # label 1 where no fault is named
    raised = lab.copy()
    raised[0] = 1
    path = _rewrite(good, tmp_path / "raised.parquet", columns=relabel(raised))
    with pytest.raises(ValueError, match=r"disagree at row 0 \(label 1, fault ''\)"):
        Recording.read(path)


def test_wrong_columns_and_types_are_named(good, tmp_path):
    def retype(name, arr):
        return lambda c: {**c, name: arr}

    n = pq.read_metadata(good).num_rows
    path = _rewrite(
        good, tmp_path / "lab64.parquet", columns=retype("label", pa.array(np.zeros(n)))
    )
    with pytest.raises(ValueError, match=r"lab64.parquet: column 'label' is double, expected int8"):
        Recording.read(path)
    path = _rewrite(
        good, tmp_path / "int.parquet", columns=retype("cmd.v", pa.array(np.zeros(n, np.int64)))
    )
    with pytest.raises(ValueError, match=r"column 'cmd.v' is int64, expected double"):
        Recording.read(path)
    nulls = pa.array([None] * n, type=pa.string())
    path = _rewrite(good, tmp_path / "nullfault.parquet", columns=retype("fault", nulls))
    with pytest.raises(ValueError, match=r"column 'fault' has missing values"):
        Recording.read(path)
    path = _rewrite(
        good, tmp_path / "short.parquet", meta=lambda d: {**d, "channels": d["channels"][:-1]}
    )
    with pytest.raises(ValueError, match=r"short.parquet: columns do not match.*'label'"):
        Recording.read(path)


@pytest.mark.exact
def test_writing_refuses_what_reading_would_refuse_and_keeps_the_old_file(rec, tmp_path):
    path = rec.write(tmp_path / "keep.parquet")
    before = path.read_bytes()
    bad_label = rec.label.copy()
    bad_label[0] = 1
    for meta, label in (
        ({**rec.meta, "faults": [3]}, rec.label),
        ({**rec.meta, "sample_rate_hz": None}, rec.label),
        (rec.meta, bad_label),
    ):
        bad = Recording(rec.t, rec.data, rec.channels, label, rec.fault, meta)
        with pytest.raises(ValueError, match=r"keep.parquet: cannot write this recording"):
            bad.write(path)
    assert path.read_bytes() == before


def write_as_version_1(rec, good, path):
    """``good`` rewritten as format version 1 wrote it: HDOP 99 without a fix."""
    fix = rec.channel("gnss.fix")

    def as_v1(c):
        hd = c["gnss.hdop"].to_numpy().copy()
        hd[fix == 0] = 99.0
        return {**c, "gnss.hdop": pa.array(hd)}

    def meta_v1(d):
        chans = [{k: v for k, v in ch.items() if k != "nan_when"} for ch in d["channels"]]
        for ch in chans:
            if ch["name"] == "gnss.hdop":
                ch.update(may_be_nan=False, description="hdop (99 without fix)")
        return {**d, "format_version": 1, "channels": chans}

    return _rewrite(good, path, meta=meta_v1, columns=as_v1)


@pytest.mark.exact
def test_version_1_files_are_converted_hdop_99_becomes_nan(rec, tmp_path, good):
    fix = rec.channel("gnss.fix")
    assert (fix == 0).any() and (fix > 0).any()
    path = write_as_version_1(rec, good, tmp_path / "v1.parquet")
    old = Recording.read(path)
    assert old.meta["format_version"] == 2 and old.meta["converted_from_version"] == 1
    hd = old.channel("gnss.hdop")
    np.testing.assert_array_equal(np.isnan(hd), fix == 0)
    np.testing.assert_array_equal(hd[fix > 0], rec.channel("gnss.hdop")[fix > 0])
    spec = {c["name"]: c for c in old.channel_specs()}
    assert spec["gnss.hdop"]["may_be_nan"] and spec["gnss.hdop"]["nan_when"]
    assert "99" not in spec["gnss.hdop"]["description"]
    assert spec["gnss.east"]["nan_when"]
    # Written again, it is a plain version-2 file.
    again = Recording.read(old.write(tmp_path / "v2.parquet"))
    assert again.data.tobytes() == old.data.tobytes() and again.meta["format_version"] == 2


def test_units_and_descriptions_are_in_the_arrow_field_metadata(rec, good):
    schema = pq.read_schema(good)
    units = {c.name: c.unit for c in CHANNELS}
    for spec in CHANNELS:
        md = schema.field(spec.name).metadata
        assert md[b"unit"].decode() == spec.unit
        assert md[b"description"].decode() == spec.description
        assert md[b"may_be_nan"] == (b"true" if spec.may_be_nan else b"false")
        assert md.get(b"nan_when", b"").decode() == spec.nan_when
    assert units["battery.voltage"] == "V"
    assert schema.field("t").metadata[b"unit"] == b"s"
    assert b"fault" in schema.field("label").metadata[b"description"]
    # The same through a dataset read and a table read.
    table = pq.read_table(good, columns=["gnss.hdop"])
    assert table.schema.field("gnss.hdop").metadata[b"nan_when"].startswith(b"no GNSS fix")


def test_unknown_channel_is_named(rec):
    with pytest.raises(ValueError, match=r"wheel.xx.speed"):
        rec.channel("wheel.xx.speed")


def test_the_format_document_describes_every_channel_and_the_version():
    from pathlib import Path

    doc = (Path(__file__).parents[2] / "docs" / "recording-format.md").read_text()
    assert f"format version {FORMAT_VERSION}" in doc
    for spec in CHANNELS:
        row = next(x for x in doc.splitlines() if x.startswith(f"| `{spec.name}` |"))
        assert f"| {spec.unit} |" in row and spec.description in row
        assert (spec.nan_when or "never") in row
