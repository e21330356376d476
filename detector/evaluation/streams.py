"""Recordings stacked into one stream of missions, and its one warm-up rule.

:class:`SeedStream` holds a stream in memory (``faultbed run`` and ``faultbed eval``:
one test seed's missions and their twins); :class:`RecordingStream` reads one from
files in bounded batches (``faultbed online``). Both place the missions by the same
spans and score the same steps.

**The warm-up rule** (:func:`scored_steps`), the same for ``faultbed run``,
``faultbed eval`` and ``faultbed online`` and for every method: the recordings are
missions replayed one after another, no window crosses a mission boundary, and the
first ``L - 1`` steps of every mission (L the Student's window) are not scored.

A 10-hour stream at 50 Hz is 1.8 million steps; read whole, its recordings alone take
gigabytes. Here the recordings are read one column at a time, only the columns the
run needs, into a column-major scratch file and back in row blocks
(:class:`RecordingStream`); the per-step results go to an append-only file
(:class:`faultbed.detector.online.steplog.StepLog`), so a run's memory does not grow
with its stream.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from faultbed.detector.evaluation.vus import find_window

from faultbed.clock import SAMPLE_RATE_HZ
from faultbed.columns import to_numpy
from faultbed.memory import give_back_arrow_memory, give_back_freed_memory

__all__ = ["MissionSpan", "RecordingStream", "SeedStream", "scored_steps"]

#: Rows a caller takes at a time (the default block of :meth:`RecordingStream.batches`).
BATCH_ROWS = 65_536
#: Rows decoded from a recording at a time.
READ_ROWS = 4_096
#: Read buffer of each column (bytes). Without one, pyarrow holds every column chunk
#: of a row group in memory while it decodes it: a 2-hour recording written in one row
#: group (360,000 rows x 47 channels) then costs ~230 MB to read, however small the
#: batches; with a 64 KiB buffer ~2 MB per column, whatever the row group's size.
READ_BUFFER = 1 << 16
#: Samples of the first channel kept to choose the VUS window (find_window reads no more).
WINDOW_SAMPLES = 20_000


def scored_steps(sizes: Sequence[int], window: int) -> np.ndarray:
    """True on the steps that have a full window of length ``window`` in their own mission.

    Parameters
    ----------
    sizes : sequence of int
        Steps of each mission, in stream order.
    window : int
        The window length L: each mission's first ``L - 1`` steps are not scored.

    Examples
    --------
    >>> scored_steps([4, 3], 3).astype(int).tolist()
    [0, 0, 1, 1, 0, 0, 1]
    """
    sizes = [int(n) for n in sizes]
    m = np.ones(sum(sizes), dtype=bool)
    start = 0
    for n in sizes:
        m[start : start + min(n, int(window) - 1)] = False
        start += n
    return m


@dataclass(frozen=True)
class MissionSpan:
    """A mission's place in the replayed stream: steps ``[start, end)``."""

    name: str
    start: int
    end: int
    faults: str

    def to_dict(self, label: np.ndarray) -> dict[str, Any]:
        """JSON form with the mission's anomaly ratio."""
        seg = label[self.start : self.end]
        return {
            "name": self.name,
            "start": self.start,
            "end": self.end,
            "faults": self.faults,
            "ratio": float(seg.mean()) if seg.size else float("nan"),
        }


@dataclass
class SeedStream:
    """The missions of one seed, their twins, and where each lies in the stream.

    Attributes
    ----------
    faulty, twin : list of (T_m, C) arrays
        Channels of each mission and of its twin.
    label : (T,) int8
        Ground truth of the faulty stream (all missions, in order).
    missions : list of MissionSpan
    window : int
        The seed's VUS-PR window.
    rate_hz : float
        Sample rate.
    """

    faulty: list[np.ndarray]
    twin: list[np.ndarray]
    label: np.ndarray
    missions: list[MissionSpan]
    window: int
    rate_hz: float = SAMPLE_RATE_HZ
    #: (T,) bool: injected steps where the fault shows in some channel against the
    #: twin (:mod:`faultbed.scenarios.truth`); None when not computed
    observable: np.ndarray | None = None
    #: each mission's fault windows (a recording's ``fault_windows``), for the
    #: lifelong figures' occurrences
    fault_windows: list[list[dict[str, Any]]] | None = None

    @classmethod
    def from_recordings(
        cls,
        faulty: Sequence[Any],
        twins: Sequence[Any],
        names: Sequence[str],
        kinds: Sequence[str],
    ) -> SeedStream:
        """From ``faultbed.scenarios.recording.Recording`` objects (missions in order)."""
        if len(faulty) != len(twins) or not faulty:
            raise ValueError(f"{len(faulty)} missions but {len(twins)} twins")
        channels = tuple(faulty[0].channels)
        spans, start = [], 0
        for rec, tw, name, kind in zip(faulty, twins, names, kinds, strict=True):
            if tuple(rec.channels) != channels or tuple(tw.channels) != channels:
                raise ValueError(f"mission {name}: channels differ from the first mission's")
            if tw.data.shape != rec.data.shape:
                raise ValueError(
                    f"mission {name}: twin has shape {tw.data.shape}, mission {rec.data.shape}"
                )
            if np.any(np.asarray(tw.label) != 0):
                raise ValueError(f"mission {name}: its twin has fault labels")
            spans.append(MissionSpan(name, start, start + rec.n_samples, kind))
            start += rec.n_samples
        label = np.concatenate([np.asarray(r.label) for r in faulty]).astype(np.int8)
        if not label.any():
            raise ValueError("the replayed missions have no fault labels: nothing to detect")
        data = [np.asarray(r.data, dtype=np.float64) for r in faulty]
        twin = [np.asarray(r.data, dtype=np.float64) for r in twins]
        from faultbed.scenarios.truth import OBSERVABLE_AT, deviations

        shows = np.concatenate([deviations(f, t).max(axis=1) >= OBSERVABLE_AT
                                for f, t in zip(data, twin, strict=True)])  # fmt: skip
        return cls(
            faulty=data,
            twin=twin,
            label=label,
            missions=spans,
            window=int(find_window(np.concatenate(data[:3]))),
            rate_hz=float(getattr(faulty[0], "sample_rate_hz", SAMPLE_RATE_HZ)),
            observable=(label > 0) & shows,
            fault_windows=[list(getattr(r, "fault_windows", [])) for r in faulty],
        )

    @property
    def n_steps(self) -> int:
        """Steps of the whole stream."""
        return int(self.label.size)

    def per_mission(self, fn, which: str = "faulty") -> np.ndarray:
        """``fn(mission array)`` for each mission, rows concatenated (no window
        crosses a seam because each call starts afresh); ``fn`` returns one row per
        step of its mission."""
        arrays = self.faulty if which == "faulty" else self.twin
        # Into one array as they come: a list and its concatenation would hold the
        # stream twice (0.9 GB for the default preset's Student features).
        out: np.ndarray | None = None
        a = 0
        for x in arrays:
            r = np.asarray(fn(x))
            if out is None:
                out = np.empty((sum(len(m) for m in arrays), *r.shape[1:]), dtype=r.dtype)
            if r.shape != (len(x), *out.shape[1:]):
                raise ValueError(
                    f"per_mission: {r.shape} rows from a mission of {len(x)} steps; "
                    f"expected {(len(x), *out.shape[1:])}"
                )
            out[a : a + len(x)] = r
            a += len(x)
        if out is None:
            raise ValueError("per_mission: the stream has no mission")
        return out

    def scored(self, L: int) -> np.ndarray:
        """True on the steps with a full window of length ``L`` in their own mission
        (the one warm-up rule, :func:`faultbed.detector.evaluation.streams.scored_steps`)."""
        return scored_steps([sp.end - sp.start for sp in self.missions], L)

    def summary(self, scored: np.ndarray) -> dict[str, Any]:
        """JSON summary: steps, scored steps, missions and their anomaly ratios."""
        return {
            "n_steps": self.n_steps,
            "n_scored": int(scored.sum()),
            "anomaly_ratio": float(self.label[scored].mean()),
            "vus_window": self.window,
            "missions": [m.to_dict(self.label) for m in self.missions],
        }


class RecordingStream:
    """Recordings replayed one after another as one stream, read in bounded batches.

    Opening checks every file completely (format, version, columns, types, an exact
    time base, labels in {0, 1} and agreeing with the fault column) in one bounded pass
    over the columns the run needs, so a bad file is refused before a run creates
    anything, as :meth:`faultbed.scenarios.recording.Recording.read` would refuse it.

    Parameters
    ----------
    paths : list of Path
        The recordings, in stream order.
    channels : tuple of str
        The channels to deliver (the Student's), in this order.

    Raises
    ------
    OSError, ValueError
        One line naming the file and what is wrong.
    """

    def __init__(self, paths: list[Path], channels: tuple[str, ...]):
        import pyarrow.compute as pc

        self.paths = [Path(p) for p in paths]
        self.channels = tuple(channels)
        self.sizes: list[int] = []
        self._v1_hdop: list[bool] = []
        self.first_columns: list[str] = []
        rates = []
        first: list[np.ndarray] = []
        for path in self.paths:
            pf, names, rate, version = _open(path)
            missing = [c for c in self.channels if c not in names]
            if missing:
                raise ValueError(
                    f"{path}: recording has no channel {missing[0]!r} the Student reads"
                )
            n = pf.metadata.num_rows
            if n == 0:
                raise ValueError(f"{path}: recording has no rows")
            self.sizes.append(n)
            # Version 1 wrote HDOP 99 without a fix; it is read as NaN, as Recording.read
            # converts it (scenarios.recording_schema.upgrade_v1).
            v1_hdop = version == 1 and "gnss.hdop" in self.channels and "gnss.fix" in names
            self._v1_hdop.append(v1_hdop)
            self.first_columns.append(names[0])
            rates.append(rate)
            kept = sum(a.size for a in first)
            off = 0
            first_v1 = version == 1 and names[0] == "gnss.hdop" and "gnss.fix" in names
            cols = ["t", names[0], "label", "fault", *(["gnss.fix"] if first_v1 else [])]
            for batch in pf.iter_batches(READ_ROWS, columns=cols):
                fault = batch.column(3)
                for col, values in (("t", batch.column(0)), ("label", batch.column(2))):
                    if values.null_count:
                        raise ValueError(f"{path}: column {col!r} has missing values")
                if fault.null_count:
                    raise ValueError(f"{path}: column 'fault' has missing values")
                t = to_numpy(batch.column(0))
                m = t.size
                if not np.array_equal(t, np.arange(off, off + m, dtype=np.float64) / rate):
                    raise ValueError(f"{path}: time column is not an exact {rate:g} Hz time base")
                label = to_numpy(batch.column(2))
                bad = np.flatnonzero((label != 0) & (label != 1))
                if bad.size:
                    k = int(bad[0])
                    raise ValueError(
                        f"{path}: column 'label': row {off + k} holds {int(label[k])}, "
                        "expected 0 or 1"
                    )
                # Not pc.not_equal(fault, ""): a Python scalar loads pandas (faultbed.columns).
                active = to_numpy(pc.binary_length(fault)) > 0
                bad = np.flatnonzero(active != (label == 1))
                if bad.size:
                    k = int(bad[0])
                    raise ValueError(
                        f"{path}: columns 'label' and 'fault' disagree at row {off + k} "
                        f"(label {int(label[k])}, fault {fault[k].as_py()!r})"
                    )
                if kept < WINDOW_SAMPLES:
                    take = min(m, WINDOW_SAMPLES - kept)
                    head = to_numpy(batch.column(1))[:take].astype(np.float64)
                    if first_v1:
                        head[to_numpy(batch.column(4))[:take] == 0] = np.nan
                    first.append(head)
                    kept += take
                off += m
        if len(set(rates)) > 1:
            raise ValueError(f"recordings have different sample rates: {sorted(set(rates))}")
        self.rate = rates[0]
        self.n = int(sum(self.sizes))
        #: The stream's first channel, as far as the VUS window needs it.
        self.first_channel = np.concatenate(first)
        give_back_freed_memory()  # the decoding's buffers

    def batches(self, start: int = 0, size: int = BATCH_ROWS) -> Iterator[dict[str, np.ndarray]]:
        """Successive ``{"data", "label"}`` blocks of exactly ``size`` rows from step
        ``start`` (the last one shorter), across recording boundaries."""
        buf_d: list[np.ndarray] = []
        buf_l: list[np.ndarray] = []
        have = 0
        offset = 0
        for path, n, v1_hdop in zip(self.paths, self.sizes, self._v1_hdop, strict=True):
            if offset + n <= start:
                offset += n
                continue
            for d, lab in self._read_rows(path, n, max(0, start - offset), v1_hdop):
                buf_d.append(d)
                buf_l.append(lab)
                have += lab.size
                while have >= size:
                    block = _take(buf_d, buf_l, size)
                    have -= size
                    yield block
            offset += n
        if have:
            yield _take(buf_d, buf_l, have)

    def _read_rows(
        self, path: Path, n: int, skip: int, v1_hdop: bool
    ) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """Rows ``skip`` to ``n - 1`` of one recording, ``(data, label)`` in blocks of
        :data:`READ_ROWS`.

        pyarrow decodes the columns of one reader together and holds every column chunk
        of a row group while it does (a 2-hour recording is one row group: ~230 MB for
        47 channels), and even one reader per column costs ~2 MB per column. So the
        channels are first copied one column at a time into a column-major scratch file
        (8 bytes a value, deleted on close), then read back row block by row block.
        """
        import tempfile

        import pyarrow.parquet as pq

        n_ch = len(self.channels)
        pf = pq.ParquetFile(path, buffer_size=READ_BUFFER)
        with tempfile.TemporaryFile(prefix="faultbed-stream-") as scratch:
            fd = scratch.fileno()
            m = n - skip
            cols = [*self.channels, "label"]
            for name in cols:
                _spill(scratch, pf, name, skip, np.float64 if name != "label" else np.int8)
            if v1_hdop:
                _spill(scratch, pf, "gnss.fix", skip, np.float64)
            scratch.flush()
            give_back_freed_memory()  # the decoding's buffers (~10 MB a recording)
            base_label = n_ch * m * 8
            for a in range(0, m, READ_ROWS):
                b = min(m, a + READ_ROWS)
                d = np.empty((b - a, n_ch))
                for i in range(n_ch):
                    d[:, i] = _pread(fd, i * m * 8 + a * 8, b - a, np.float64)
                if v1_hdop:
                    no_fix = _pread(fd, base_label + m + a * 8, b - a, np.float64) == 0
                    d[no_fix, self.channels.index("gnss.hdop")] = np.nan
                yield d, _pread(fd, base_label + a, b - a, np.int8)

    def missions(self) -> list[str]:
        """The recordings' file stems, in order (a step's ``mission`` column)."""
        return [p.stem for p in self.paths]


def _spill(f: Any, pf: Any, name: str, skip: int, dtype: Any) -> None:
    """Append column ``name`` of ``pf`` from row ``skip`` on to file ``f`` (one reader;
    what pyarrow's pool kept of it is released after it)."""
    for batch in pf.iter_batches(READ_ROWS, columns=[name], use_threads=False):
        v = to_numpy(batch.column(0), missing_as_nan=True)
        if skip >= v.size:
            skip -= v.size
            continue
        f.write(memoryview(np.ascontiguousarray(v[skip:], dtype=dtype)))
        skip = 0
    give_back_arrow_memory()


def _pread(fd: int, offset: int, count: int, dtype: Any) -> np.ndarray:
    """``count`` values of ``dtype`` at byte ``offset`` of file descriptor ``fd``."""
    import os

    size = count * np.dtype(dtype).itemsize
    data = os.pread(fd, size, offset)
    if len(data) != size:
        raise OSError("scratch file of the recording stream is short")
    return np.frombuffer(data, dtype=dtype)


def _take(buf_d: list[np.ndarray], buf_l: list[np.ndarray], size: int) -> dict[str, np.ndarray]:
    """The first ``size`` rows of the buffers, removed from them."""
    out_d, out_l, got = [], [], 0
    while got < size:
        d, lab = buf_d[0], buf_l[0]
        k = min(size - got, d.shape[0])
        out_d.append(d[:k])
        out_l.append(lab[:k])
        if k == d.shape[0]:
            buf_d.pop(0)
            buf_l.pop(0)
        else:
            buf_d[0], buf_l[0] = d[k:], lab[k:]
        got += k
    data = out_d[0] if len(out_d) == 1 else np.concatenate(out_d)
    label = out_l[0] if len(out_l) == 1 else np.concatenate(out_l)
    return {"data": np.ascontiguousarray(data), "label": label}


def _open(path: Path) -> tuple[Any, list[str], float, int]:
    """Open a recording's Parquet file; check its metadata (the recording schema) and
    column layout as :meth:`faultbed.scenarios.recording.Recording.read` does. Returns the file,
    channel names, sample rate and format version."""
    import pyarrow.parquet as pq
    from faultbed.scenarios.recording import check_schema

    if not path.exists():
        raise OSError(f"{path}: no such file")
    if not path.is_file():
        raise OSError(f"{path}: not a file")
    try:
        pf = pq.ParquetFile(path, buffer_size=READ_BUFFER)
    except PermissionError as exc:
        raise OSError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except Exception:  # pyarrow raises several types for garbage
        raise ValueError(f"{path}: not a readable Parquet file") from None
    meta, version, names = check_schema(path, pf.schema_arrow)
    if not names:
        raise ValueError(f"{path}: recording has no channels")
    return pf, names, float(meta["sample_rate_hz"]), int(version)
