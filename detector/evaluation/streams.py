"""Recordings stacked into one stream, its one warm-up rule, and the bounded-memory
input and output of a long online run.

**The warm-up rule** (:func:`scored_steps`), the same for ``faultbed run``,
``faultbed eval`` and ``faultbed online`` and for every method: the recordings are
missions replayed one after another, no window crosses a mission boundary, and the
first ``L - 1`` steps of every mission (L the Student's window) are not scored.

A 10-hour stream at 50 Hz is 1.8 million steps; read whole, its recordings alone take
gigabytes. Here the recordings are read in row batches of only the columns the run
needs (:class:`RecordingStream`), and the per-step results go to an append-only file
of fixed-size records (:class:`StepLog`), so a run's memory does not grow with its
stream (the final VUS-PR, which needs every score at once, reads them back: 9 bytes a
step).

Examples
--------
>>> import tempfile, numpy as np
>>> log = StepLog(tempfile.mkdtemp() + "/steps.bin")
>>> log.append(np.array([0.5, 0.7]), np.array([1.0, 2.0]), np.array([False, True]),
...            np.array([0, 1], dtype=np.int8))
>>> log.sync(); len(log), log.read(0, 2)["asked"].tolist()
(2, [False, True])
>>> log.truncate(1); len(log)
1
>>> log.close()
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["STEP_RECORD", "RecordingStream", "StepLog", "scored_steps"]

#: One step's results on disk (18 bytes, little-endian, no padding).
STEP_RECORD = np.dtype([("score", "<f8"), ("uncertainty", "<f8"), ("asked", "?"), ("label", "i1")])
#: Rows read from a recording at a time.
BATCH_ROWS = 65_536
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
            for batch in pf.iter_batches(BATCH_ROWS, columns=cols):
                t = batch.column(0).to_numpy()
                m = t.size
                if not np.array_equal(t, np.arange(off, off + m, dtype=np.float64) / rate):
                    raise ValueError(f"{path}: time column is not an exact {rate:g} Hz time base")
                label = batch.column(2).to_numpy(zero_copy_only=False)
                fault = batch.column(3)
                if fault.null_count or batch.column(2).null_count:
                    col = "fault" if fault.null_count else "label"
                    raise ValueError(f"{path}: column {col!r} has missing values")
                bad = np.flatnonzero((label != 0) & (label != 1))
                if bad.size:
                    k = int(bad[0])
                    raise ValueError(
                        f"{path}: column 'label': row {off + k} holds {int(label[k])}, "
                        "expected 0 or 1"
                    )
                active = pc.not_equal(fault, "").to_numpy(zero_copy_only=False)
                bad = np.flatnonzero(active != (label == 1))
                if bad.size:
                    k = int(bad[0])
                    raise ValueError(
                        f"{path}: columns 'label' and 'fault' disagree at row {off + k} "
                        f"(label {int(label[k])}, fault {fault[k].as_py()!r})"
                    )
                if kept < WINDOW_SAMPLES:
                    take = min(m, WINDOW_SAMPLES - kept)
                    head = batch.column(1).to_numpy()[:take].astype(np.float64)
                    if first_v1:
                        head[batch.column(4).to_numpy()[:take] == 0] = np.nan
                    first.append(head)
                    kept += take
                off += m
        if len(set(rates)) > 1:
            raise ValueError(f"recordings have different sample rates: {sorted(set(rates))}")
        self.rate = rates[0]
        self.n = int(sum(self.sizes))
        #: The stream's first channel, as far as the VUS window needs it.
        self.first_channel = np.concatenate(first)

    def batches(self, start: int = 0, size: int = BATCH_ROWS) -> Iterator[dict[str, np.ndarray]]:
        """Successive ``{"data", "label"}`` blocks of exactly ``size`` rows from step
        ``start`` (the last one shorter), across recording boundaries."""
        import pyarrow.parquet as pq

        buf_d: list[np.ndarray] = []
        buf_l: list[np.ndarray] = []
        have = 0
        offset = 0
        n_ch = len(self.channels)
        for path, n, v1_hdop in zip(self.paths, self.sizes, self._v1_hdop, strict=True):
            if offset + n <= start:
                offset += n
                continue
            skip = max(0, start - offset)
            pf = pq.ParquetFile(path)
            extra = ["gnss.fix"] if v1_hdop else []
            for batch in pf.iter_batches(BATCH_ROWS, columns=[*self.channels, "label", *extra]):
                m = batch.num_rows
                if skip >= m:
                    skip -= m
                    continue
                d = np.empty((m - skip, n_ch))
                for i in range(n_ch):
                    d[:, i] = batch.column(i).to_numpy()[skip:]
                if v1_hdop:
                    no_fix = batch.column(n_ch + 1).to_numpy()[skip:] == 0
                    d[no_fix, self.channels.index("gnss.hdop")] = np.nan
                buf_d.append(d)
                buf_l.append(batch.column(n_ch).to_numpy()[skip:].astype(np.int8))
                have += m - skip
                skip = 0
                while have >= size:
                    block = _take(buf_d, buf_l, size)
                    have -= size
                    yield block
            offset += n
        if have:
            yield _take(buf_d, buf_l, have)

    def missions(self) -> list[str]:
        """The recordings' file stems, in order (a step's ``mission`` column)."""
        return [p.stem for p in self.paths]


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
        pf = pq.ParquetFile(path)
    except PermissionError as exc:
        raise OSError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except Exception:  # pyarrow raises several types for garbage
        raise ValueError(f"{path}: not a readable Parquet file") from None
    meta, version, names = check_schema(path, pf.schema_arrow)
    if not names:
        raise ValueError(f"{path}: recording has no channels")
    return pf, names, float(meta["sample_rate_hz"]), int(version)


class StepLog:
    """Append-only file of :data:`STEP_RECORD` records, one per step.

    Written ahead of each checkpoint and ``fsync``'ed with it; on ``--resume`` it is
    truncated to the checkpoint's step (records past it belong to the steps replayed
    again). Reading back is by ranges, so no caller needs the whole file in memory.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        try:
            self._f = open(self.path, "ab+")
        except OSError as exc:
            raise OSError(f"{self.path}: cannot write ({exc.strerror or exc})") from None

    def __len__(self) -> int:
        self._f.flush()
        return os.fstat(self._f.fileno()).st_size // STEP_RECORD.itemsize

    def append(
        self, score: np.ndarray, uncertainty: np.ndarray, asked: np.ndarray, label: np.ndarray
    ) -> None:
        """Add one record per step (not yet durable: see :meth:`sync`)."""
        rec = np.empty(len(score), dtype=STEP_RECORD)
        rec["score"], rec["uncertainty"] = score, uncertainty
        rec["asked"], rec["label"] = asked, label
        self._f.write(rec.tobytes())

    def sync(self) -> None:
        """Make every appended record durable (before a checkpoint names them)."""
        self._f.flush()
        os.fsync(self._f.fileno())

    def truncate(self, n: int) -> None:
        """Keep the first ``n`` records.

        Raises
        ------
        ValueError
            When the file holds fewer than ``n`` (it does not belong to the checkpoint).
        """
        have = len(self)
        if have < n:
            raise ValueError(f"{self.path}: holds {have} steps, the checkpoint needs {n}")
        self._f.truncate(n * STEP_RECORD.itemsize)
        self._f.seek(0, os.SEEK_END)
        self.sync()

    def read(self, start: int, stop: int) -> np.ndarray:
        """Records ``start`` to ``stop - 1``."""
        self._f.flush()
        count = max(0, stop - start)
        self._f.seek(start * STEP_RECORD.itemsize)
        data = self._f.read(count * STEP_RECORD.itemsize)
        self._f.seek(0, os.SEEK_END)
        return np.frombuffer(data, dtype=STEP_RECORD)

    def column(self, name: str) -> np.ndarray:
        """One field over every record (read in blocks)."""
        n = len(self)
        out = np.empty(n, dtype=STEP_RECORD[name])
        for k in range(0, n, BATCH_ROWS * 4):
            out[k : k + BATCH_ROWS * 4] = self.read(k, min(n, k + BATCH_ROWS * 4))[name]
        return out

    def close(self) -> None:
        """Close the file (what was synced is on disk)."""
        self._f.close()
