"""Property-based fuzzing of the recording reader.

Every mutated file (metadata values, keys, fault windows, channel entries, labels,
fault names, columns, raw metadata bytes) must end in a successful read of a
consistent recording or in one ``ValueError`` line naming the file: never another
exception type, never a multi-line message.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from faultbed.scenarios.recording import Recording, time_base
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

N = 20
SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])

json_scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**70), 2**70),
    st.integers(-(10**400), 10**400),  # beyond float range: JSON allows it
    st.floats(allow_nan=False, allow_infinity=False),
    st.text(max_size=8),
)
json_values = st.recursive(
    json_scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=4)
    ),
    max_leaves=12,
)


def _base() -> tuple[dict, dict[str, pa.Array]]:
    """A valid two-channel recording's metadata and columns."""
    label = np.zeros(N, np.int8)
    label[5:10] = 1
    fault = ["drain" if x else "" for x in label]
    rec = Recording(
        time_base(N),
        np.c_[np.arange(N, dtype=float), np.where(np.arange(N) < 3, np.nan, 1.0)],
        ["cmd.v", "gnss.hdop"],
        label,
        fault,
        {
            "seed": 1,
            "channels": [
                {"name": "cmd.v", "unit": "m/s", "description": "speed", "may_be_nan": False},
                {
                    "name": "gnss.hdop",
                    "unit": "1",
                    "description": "hdop",
                    "may_be_nan": True,
                    "nan_when": "no GNSS fix (gnss.fix == 0)",
                },
            ],
            "faults": [
                {
                    "name": "drain",
                    "kind": "power_drain",
                    "start": 0.1,
                    "end": 0.2,
                    "profile": "abrupt",
                    "target": None,
                    "parameters": {"r": 8.0},
                }
            ],
            "waypoints": {"reached": 1, "total": 2, "points": [[0, 0], [1, 1]]},
            "start": {"payload_kg": 1.0},
        },
    )
    with tempfile.TemporaryDirectory() as d:
        table = pq.read_table(rec.write(Path(d) / "base.parquet"))
    meta = json.loads(table.schema.metadata[b"faultbed"])
    return meta, {n: table.column(n).combine_chunks() for n in table.column_names}


BASE_META, BASE_COLS = _base()


def _read_one(meta_bytes: bytes, cols: dict[str, pa.Array]) -> None:
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "fuzz.parquet"
        table = pa.table(cols).replace_schema_metadata({b"faultbed": meta_bytes})
        pq.write_table(table, path)
        try:
            rec = Recording.read(path)
        except ValueError as exc:
            msg = str(exc)
            assert msg.startswith(str(path)), msg
            assert "\n" not in msg and len(msg) < 400, msg
            return
        # Success: a consistent recording.
        assert set(np.unique(rec.label).tolist()) <= {0, 1}
        assert all(bool(f) == bool(v) for f, v in zip(rec.fault, rec.label, strict=True))
        assert rec.data.shape == (rec.n_samples, len(rec.channels))
        assert rec.sample_rate_hz > 0
        assert isinstance(rec.fault_windows, list)


def _dump(meta) -> bytes:
    return json.dumps(meta).encode()


@SETTINGS
@given(key=st.sampled_from([*BASE_META, "extra"]), value=json_values)
def test_any_value_at_any_top_level_key(key, value):
    _read_one(_dump({**BASE_META, key: value}), BASE_COLS)


extreme_numbers = st.one_of(
    st.integers(-(10**400), 10**400),
    st.floats(),  # NaN and infinities cannot come from JSON, but huge values can
    st.sampled_from([0, -1, 10**309, -(10**309), 1e308, 5e-324]),
)


@SETTINGS
@given(
    key=st.sampled_from(["sample_rate_hz", "seed", "duration_s", "format_version"]),
    value=extreme_numbers,
)
def test_extreme_numbers_at_numeric_keys(key, value):
    meta = {**BASE_META, key: value}
    _read_one(json.dumps(meta).encode(), BASE_COLS)


@SETTINGS
@given(field=st.sampled_from(["start", "end"]), value=extreme_numbers)
def test_extreme_numbers_in_fault_windows(field, value):
    meta = json.loads(json.dumps(BASE_META))
    meta["faults"][0][field] = value
    _read_one(json.dumps(meta).encode(), BASE_COLS)


@SETTINGS
@given(keys=st.sets(st.sampled_from(list(BASE_META))))
def test_any_keys_missing(keys):
    _read_one(_dump({k: v for k, v in BASE_META.items() if k not in keys}), BASE_COLS)


@SETTINGS
@given(
    where=st.sampled_from(["faults", "channels"]),
    index=st.integers(0, 1),
    field=st.sampled_from(
        [
            "name",
            "kind",
            "start",
            "end",
            "profile",
            "target",
            "parameters",
            "unit",
            "description",
            "may_be_nan",
            "nan_when",
            "x",
        ]
    ),
    value=json_values,
    drop=st.booleans(),
)
def test_any_value_inside_fault_windows_and_channel_entries(where, index, field, value, drop):
    meta = json.loads(json.dumps(BASE_META))
    items = meta[where]
    if index < len(items):
        if drop:
            items[index].pop(field, None)
        else:
            items[index][field] = value
    else:
        items.append(value)
    _read_one(_dump(meta), BASE_COLS)


@SETTINGS
@given(
    label=st.lists(
        st.one_of(st.sampled_from([0, 1]), st.integers(-128, 127)), min_size=N, max_size=N
    ),
    fault=st.lists(st.sampled_from(["", "drain", "a+b", " "]), min_size=N, max_size=N),
)
def test_any_labels_and_fault_names(label, fault):
    cols = {
        **BASE_COLS,
        "label": pa.array(label, type=pa.int8()),
        "fault": pa.array(fault, type=pa.string()),
    }
    _read_one(_dump(BASE_META), cols)


column_types = st.sampled_from(
    [pa.float64(), pa.float32(), pa.int8(), pa.int64(), pa.string(), pa.bool_()]
)


@SETTINGS
@given(
    op=st.sampled_from(["drop", "retype", "rename", "swap", "nulls", "shift_t", "add"]),
    name=st.sampled_from(list(BASE_COLS)),
    dtype=column_types,
)
def test_any_column_change(op, name, dtype):
    cols = dict(BASE_COLS)
    if op == "drop":
        cols.pop(name)
    elif op == "retype":
        try:
            cols[name] = cols[name].cast(dtype, safe=False)
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
            cols[name] = pa.array([None] * N, type=dtype)
    elif op == "rename":
        cols = {("renamed" if k == name else k): v for k, v in cols.items()}
    elif op == "swap":
        keys = list(cols)
        i = keys.index(name)
        keys[i], keys[-1 - i] = keys[-1 - i], keys[i]
        cols = {k: cols[k] for k in keys}
    elif op == "nulls":
        cols[name] = pa.array([None] * N, type=cols[name].type)
    elif op == "shift_t":
        cols["t"] = pa.array(time_base(N) + 0.001)
    else:
        cols["extra"] = pa.array(np.zeros(N))
    _read_one(_dump(BASE_META), cols)


@SETTINGS
@given(raw=st.one_of(st.binary(max_size=64), json_values.map(lambda v: json.dumps(v).encode())))
def test_any_metadata_bytes(raw):
    _read_one(raw, BASE_COLS)


def test_deeply_nested_metadata_is_refused_in_one_line():
    deep = "[" * 100_000 + "]" * 100_000
    _read_one(deep.encode(), BASE_COLS)
