"""One mission's recording, and its self-describing Parquet file (DESIGN.md section 2).

File layout: column ``t`` (float64 seconds, exactly ``k / sample_rate``), one float64
column per channel in the order of the metadata's channel list, ``label`` (int8, 1
where any fault is active) and ``fault`` (string, active fault names joined by
``+``). The Parquet key-value metadata ``faultbed`` holds a JSON document with the
format version, package version, scenario, seed, sample rate, robot parameters, the
channels' units, descriptions and NaN rule, the fault windows and the waypoint count.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

FORMAT_NAME = "faultbed.recording"
FORMAT_VERSION = 1
META_KEY = b"faultbed"
SAMPLE_RATE_HZ = 50.0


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
        Channel names (``sim.channels.CHANNELS`` order for simulated missions).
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
        meta.setdefault("format", FORMAT_NAME)
        meta.setdefault("format_version", FORMAT_VERSION)
        meta.setdefault("package_version", package_version())
        meta.setdefault("sample_rate_hz", SAMPLE_RATE_HZ)
        if not any(isinstance(c, dict) for c in meta.get("channels", [])):
            meta["channels"] = [{"name": n} for n in self.channels]
        try:
            text = json.dumps(meta, allow_nan=False, default=_plain)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{path}: recording metadata is not plain JSON ({exc})") from None

        columns = {"t": pa.array(self.t, type=pa.float64())}
        for i, name in enumerate(self.channels):
            columns[name] = pa.array(self.data[:, i], type=pa.float64())
        columns["label"] = pa.array(self.label, type=pa.int8())
        columns["fault"] = pa.array(self.fault, type=pa.string())
        table = pa.table(columns)
        table = table.replace_schema_metadata({META_KEY: text.encode("utf-8")})

        folder = path.parent if str(path.parent) else Path(".")
        if not folder.is_dir():
            raise OSError(f"{path}: folder {folder} does not exist")
        try:
            # The writer's pid in the name tells a stale temp file from a live one.
            fd, tmp = tempfile.mkstemp(
                prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp", dir=folder
            )
        except OSError as exc:
            raise OSError(f"{path}: cannot write there ({exc.strerror or exc})") from None
        try:
            os.fchmod(fd, _new_file_mode())  # mkstemp makes 0600; a dataset is shared
        finally:
            os.close(fd)
        try:
            pq.write_table(table, tmp, compression="zstd")
            os.replace(tmp, path)
        except BaseException as exc:
            Path(tmp).unlink(missing_ok=True)
            if isinstance(exc, OSError):
                raise OSError(f"{path}: cannot write ({exc.strerror or exc})") from None
            raise
        return path

    @classmethod
    def read(cls, path: str | os.PathLike) -> Recording:
        """Read a recording written by :meth:`write`.

        Raises
        ------
        OSError
            The file is missing or unreadable (message names it).
        ValueError
            The file is not Parquet, not a faultbed recording, of a newer format, or
            its columns contradict its metadata (message names the file).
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
        raw = (table.schema.metadata or {}).get(META_KEY)
        if raw is None:
            raise ValueError(f"{path}: not a faultbed recording (no 'faultbed' metadata)")
        try:
            meta = json.loads(raw.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError):
            raise ValueError(f"{path}: corrupt faultbed metadata (not JSON)") from None
        if not isinstance(meta, dict) or meta.get("format") != FORMAT_NAME:
            raise ValueError(f"{path}: not a faultbed recording (unknown format)")
        version = meta.get("format_version")
        if not isinstance(version, int) or version > FORMAT_VERSION or version < 1:
            raise ValueError(
                f"{path}: recording format version {version!r} is not supported "
                f"(this faultbed reads 1..{FORMAT_VERSION})"
            )
        chans = meta.get("channels")
        if not isinstance(chans, list) or not all(
            isinstance(c, dict) and isinstance(c.get("name"), str) for c in chans
        ):
            raise ValueError(f"{path}: corrupt faultbed metadata (channel list)")
        names = [c["name"] for c in chans]
        expected = ["t", *names, "label", "fault"]
        if table.column_names != expected:
            raise ValueError(f"{path}: columns do not match the recording's channel list")
        try:
            t = table.column("t").to_numpy().astype(np.float64, copy=False)
            data = np.empty((table.num_rows, len(names)), dtype=np.float64)
            for i, name in enumerate(names):
                col = table.column(name)
                if not _is_float64(col.type):
                    raise ValueError(name)
                data[:, i] = col.to_numpy()
            label = table.column("label").to_numpy()
            fault = table.column("fault").to_pylist()
        except Exception:  # wrong column types in a foreign file
            raise ValueError(f"{path}: column types do not match a faultbed recording") from None
        if label.dtype != np.int8 or any(f is None for f in fault):
            raise ValueError(f"{path}: label/fault columns are not int8/string")
        rate = float(meta.get("sample_rate_hz", SAMPLE_RATE_HZ))
        if t.shape[0] and not np.array_equal(t, time_base(t.shape[0], rate)):
            raise ValueError(f"{path}: time column is not an exact {rate:g} Hz time base")
        return cls(t, data, names, label, fault, meta)


def _plain(value: Any) -> Any:
    """JSON fallback for numpy scalars and arrays in metadata (fault parameters)."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, set | frozenset | tuple):
        return sorted(value) if isinstance(value, set | frozenset) else list(value)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def _is_float64(dtype: Any) -> bool:
    import pyarrow as pa

    return dtype == pa.float64()


def _new_file_mode() -> int:
    """``0o666`` less the umask: the mode ``open()`` would give a new file."""
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask
