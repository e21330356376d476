"""One mission's recording, and its self-describing Parquet file.

File layout: column ``t`` (float64 seconds, exactly ``k / sample_rate``), one float64
column per channel in the order of the metadata's channel list, ``label`` (int8, 1
where any fault is active) and ``fault`` (string, active fault names joined by
``+``). The Parquet key-value metadata ``faultbed`` holds a JSON document with the
format version, package version, scenario, seed, sample rate, robot parameters, the
channels' units, descriptions and NaN rule, the fault windows and the waypoint count;
each column's Arrow field metadata repeats its unit and description (``unit``,
``description``, ``may_be_nan``, ``nan_when``) for tools that read only the schema.
The metadata is checked against :mod:`faultbed.scenarios.recording_schema` on every read and
write. The full description is ``docs/recording-format.md``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from faultbed.scenarios.recording_schema import FORMAT_NAME, FORMAT_VERSION, check_meta, upgrade_v1

from faultbed.clock import SAMPLE_RATE_HZ
from faultbed.files import atomic_path

META_KEY = b"faultbed"


def package_version() -> str:
    """The installed faultbed version, or ``"unknown"`` when run from a bare tree."""
    try:
        from importlib.metadata import version

        return version("faultbed")
    except Exception:  # a missing distribution must not break writes
        return "unknown"


def time_base(n: int, sample_rate_hz: float = SAMPLE_RATE_HZ) -> np.ndarray:
    """Sample times ``k / rate`` for k = 0..n-1 (exact multiples, no accumulation).

    Examples
    --------
    >>> time_base(3).tolist()
    [0.0, 0.02, 0.04]
    """
    return np.arange(n, dtype=np.float64) / float(sample_rate_hz)


@dataclass
class Recording:
    """A recorded mission: channel data, ground-truth labels and metadata.

    Parameters
    ----------
    t : ndarray (T,)
        Sample times in seconds, float64, ``k / sample_rate``.
    data : ndarray (T, C)
        Channel values, float64, columns in ``channels`` order.
    channels : sequence of str
        Channel names (``faultbed.sim.channels.CHANNELS`` order for simulated missions).
    label : ndarray (T,)
        int8, 1 where any fault is active.
    fault : sequence of str (T,)
        Active fault names joined by ``+``; ``""`` when none.
    meta : dict
        JSON-serialisable metadata (see the module docstring).

    Examples
    --------
    >>> import numpy as np
    >>> rec = Recording(time_base(2), np.zeros((2, 1)), ["cmd.v"], np.zeros(2, np.int8),
    ...                 ["", ""], {"seed": 0})
    >>> rec.channel("cmd.v").tolist(), rec.n_samples
    ([0.0, 0.0], 2)
    """

    t: np.ndarray
    data: np.ndarray
    channels: Sequence[str]
    label: np.ndarray
    fault: Sequence[str]
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.t = np.asarray(self.t, dtype=np.float64)
        self.data = np.asarray(self.data, dtype=np.float64)
        self.channels = tuple(str(c) for c in self.channels)
        self.label = np.asarray(self.label, dtype=np.int8)
        self.fault = [str(f) for f in self.fault]
        n = self.t.shape[0]
        if self.data.ndim != 2 or self.data.shape != (n, len(self.channels)):
            raise ValueError(
                f"recording data has shape {self.data.shape}, expected ({n}, {len(self.channels)})"
            )
        if self.label.shape != (n,) or len(self.fault) != n:
            raise ValueError("recording label and fault must have one entry per sample")
        if len(set(self.channels)) != len(self.channels):
            raise ValueError("recording channel names must be unique")

    @property
    def n_samples(self) -> int:
        """Number of samples."""
        return int(self.t.shape[0])

    @property
    def sample_rate_hz(self) -> float:
        """Sample rate from the metadata (50 Hz unless stated otherwise)."""
        return float(self.meta.get("sample_rate_hz", SAMPLE_RATE_HZ))

    @property
    def fault_windows(self) -> list[dict[str, Any]]:
        """The metadata's fault windows (``name``, ``kind``, ``start``, ``end``, ...)."""
        return list(self.meta.get("faults", []))

    def channel(self, name: str) -> np.ndarray:
        """The column of one channel (a view); ValueError naming an unknown channel."""
        try:
            i = self.channels.index(name)
        except ValueError:
            raise ValueError(f"recording has no channel {name!r}") from None
        return self.data[:, i]

    def channel_specs(self) -> list[dict[str, Any]]:
        """Per-channel unit, description and NaN rule from the metadata."""
        specs = {c["name"]: c for c in self.meta.get("channels", []) if "name" in c}
        return [specs.get(n, {"name": n, "unit": "", "description": ""}) for n in self.channels]

    # ------------------------------------------------------------------ file I/O
    def write(self, path: str | os.PathLike) -> Path:
        """Write the Parquet file atomically (temp file in the same folder + rename).

        Returns the path written. Raises OSError naming the path when the folder is
        missing or not writable; nothing half-written is ever left at ``path``.
        """
        import pyarrow as pa
        import pyarrow.parquet as pq

        path = Path(path)
        meta = dict(self.meta)
        # What this code writes is this version, whatever the metadata was read as.
        meta["format"] = FORMAT_NAME
        meta["format_version"] = FORMAT_VERSION
        meta.setdefault("package_version", package_version())
        meta.setdefault("sample_rate_hz", SAMPLE_RATE_HZ)
        if not any(isinstance(c, dict) for c in meta.get("channels", [])):
            meta["channels"] = [{"name": n} for n in self.channels]
        try:
            text = json.dumps(meta, allow_nan=False, default=_plain)
            check_meta(json.loads(text))
            names = [c["name"] for c in meta["channels"]]
            if names != list(self.channels):
                raise ValueError("metadata key 'channels': names differ from the data's")
            _check_labels(self.label, self.fault)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{path}: cannot write this recording: {exc}") from None

        fields = [pa.field("t", pa.float64(), metadata=_field_meta("s", "seconds from start"))]
        arrays = [pa.array(self.t, type=pa.float64())]
        for i, spec in enumerate(meta["channels"]):
            fields.append(pa.field(spec["name"], pa.float64(), metadata=_channel_meta(spec)))
            arrays.append(pa.array(self.data[:, i], type=pa.float64()))
        fields.append(pa.field("label", pa.int8(), metadata=_field_meta("1", LABEL_DOC)))
        arrays.append(pa.array(self.label, type=pa.int8()))
        fields.append(pa.field("fault", pa.string(), metadata=_field_meta("", FAULT_DOC)))
        arrays.append(pa.array(self.fault, type=pa.string()))
        schema = pa.schema(fields, metadata={META_KEY: text.encode("utf-8")})
        table = pa.Table.from_arrays(arrays, schema=schema)

        with atomic_path(path, what="the recording") as tmp:
            pq.write_table(table, tmp, compression="zstd")
        return path

    @classmethod
    def read(cls, path: str | os.PathLike) -> Recording:
        """Read a recording written by :meth:`write`.

        Raises
        ------
        OSError
            The file is missing or unreadable (message names it).
        ValueError
            One line naming the file and the culprit: not Parquet, not a faultbed
            recording, a newer or unknown format version, metadata that breaks the
            schema (the key is named), columns that contradict the metadata, labels
            outside {0, 1} or a ``label``/``fault`` mismatch (the first bad row).

        Notes
        -----
        A version-1 recording is read and converted in memory by
        :func:`faultbed.scenarios.recording_schema.upgrade_v1` (HDOP 99 without a fix becomes
        NaN); its metadata then says ``converted_from_version: 1``.
        """
        import pyarrow.parquet as pq

        path = Path(path)
        if not path.exists():
            raise OSError(f"{path}: no such file")
        if not path.is_file():
            raise OSError(f"{path}: not a file")
        try:
            table = pq.read_table(path)
        except OSError as exc:
            if isinstance(exc, PermissionError):
                raise OSError(f"{path}: cannot read ({exc.strerror or exc})") from None
            raise ValueError(f"{path}: not a readable Parquet file") from None
        except Exception:  # pyarrow raises several types for garbage
            raise ValueError(f"{path}: not a readable Parquet file") from None
        meta, version, names = check_schema(path, table.schema)
        t = table.column("t").to_numpy().astype(np.float64, copy=False)
        data = np.empty((table.num_rows, len(names)), dtype=np.float64)
        for i, name in enumerate(names):
            data[:, i] = table.column(name).to_numpy()
        label_col = table.column("label")
        if label_col.null_count or table.column("fault").null_count:
            col = "label" if label_col.null_count else "fault"
            raise ValueError(f"{path}: column {col!r} has missing values")
        label = label_col.to_numpy()
        fault = table.column("fault").to_pylist()
        try:
            _check_labels(label, fault)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None
        rate = float(meta["sample_rate_hz"])
        if t.shape[0] and not np.array_equal(t, time_base(t.shape[0], rate)):
            raise ValueError(f"{path}: time column is not an exact {rate:g} Hz time base")
        if version == 1:
            meta = upgrade_v1(meta, names, data)
        return cls(t, data, names, label, fault, meta)


def check_schema(path: str | os.PathLike, schema: Any) -> tuple[dict[str, Any], int, list[str]]:
    """Check a recording file's Arrow schema: the ``faultbed`` metadata (its schema and
    version), the column layout the metadata announces, and each column's type.

    Shared by :meth:`Recording.read` and the batched reader of ``faultbed online``, so
    both refuse the same files with the same one-line ``ValueError`` naming ``path``.
    Returns the metadata, its format version and the channel names.
    """
    raw = (schema.metadata or {}).get(META_KEY)
    if raw is None:
        raise ValueError(f"{path}: not a faultbed recording (no 'faultbed' metadata)")
    try:
        meta = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError):
        raise ValueError(f"{path}: corrupt faultbed metadata (not JSON)") from None
    try:
        version = check_meta(meta)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    names = [c["name"] for c in meta["channels"]]
    expected = ["t", *names, "label", "fault"]
    cols = list(schema.names)
    if cols != expected:
        first = next(
            (i for i, (a, b) in enumerate(zip(cols, expected, strict=False)) if a != b),
            min(len(cols), len(expected)),
        )
        got = repr(cols[first]) if first < len(cols) else "nothing"
        want = repr(expected[first]) if first < len(expected) else "nothing"
        raise ValueError(
            f"{path}: columns do not match the metadata's channel list "
            f"(column {first}: expected {want}, got {got})"
        )
    for col in schema:
        want = {"label": "int8", "fault": "string"}.get(col.name, "double")
        if not _has_type(col.type, want):
            raise ValueError(f"{path}: column {col.name!r} is {col.type}, expected {want}")
    return meta, int(version), names


LABEL_DOC = "1 where any fault is active (ground truth), else 0"
FAULT_DOC = "names of the active faults joined by '+', empty when none"


def _check_labels(label: np.ndarray, fault: Sequence[str]) -> None:
    """Labels are 0 or 1, and 1 exactly where a fault is named (first bad row named)."""
    label = np.asarray(label)
    bad = np.flatnonzero((label != 0) & (label != 1))
    if bad.size:
        k = int(bad[0])
        raise ValueError(f"column 'label': row {k} holds {int(label[k])}, expected 0 or 1")
    named = np.fromiter((bool(f) for f in fault), dtype=bool, count=len(fault))
    bad = np.flatnonzero(named != (label == 1))
    if bad.size:
        k = int(bad[0])
        raise ValueError(
            f"columns 'label' and 'fault' disagree at row {k} "
            f"(label {int(label[k])}, fault {fault[k]!r})"
        )


def _field_meta(unit: str, description: str) -> dict[bytes, bytes]:
    return {b"unit": unit.encode("utf-8"), b"description": description.encode("utf-8")}


def _channel_meta(spec: dict[str, Any]) -> dict[bytes, bytes]:
    """Arrow field metadata of a channel column: its metadata entry's strings."""
    out = _field_meta(str(spec.get("unit", "")), str(spec.get("description", "")))
    out[b"may_be_nan"] = b"true" if spec.get("may_be_nan") else b"false"
    if spec.get("nan_when"):
        out[b"nan_when"] = str(spec["nan_when"]).encode("utf-8")
    return out


def _plain(value: Any) -> Any:
    """JSON fallback for numpy scalars and arrays in metadata (fault parameters)."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, set | frozenset | tuple):
        return sorted(value) if isinstance(value, set | frozenset) else list(value)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def _has_type(dtype: Any, want: str) -> bool:
    import pyarrow as pa

    if want == "string":
        return pa.types.is_string(dtype) or pa.types.is_large_string(dtype)
    return dtype == (pa.int8() if want == "int8" else pa.float64())
