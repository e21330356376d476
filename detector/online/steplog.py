"""The per-step results of a long online run, in an append-only file.

A 10-hour stream at 50 Hz is 1.8 million steps; the per-step results go to a file of
fixed-size records as they are made, so a run's memory does not grow with its stream
(the final VUS-PR, which needs every score at once, reads them back: 9 bytes a step).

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
from pathlib import Path

import numpy as np

__all__ = ["STEP_RECORD", "StepLog"]

#: One step's results on disk (18 bytes, little-endian, no padding).
STEP_RECORD = np.dtype([("score", "<f8"), ("uncertainty", "<f8"), ("asked", "?"), ("label", "i1")])
#: Records read back at a time.
_READ_ROWS = 262_144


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
        for k in range(0, n, _READ_ROWS):
            out[k : k + _READ_ROWS] = self.read(k, min(n, k + _READ_ROWS))[name]
        return out

    def close(self) -> None:
        """Close the file (what was synced is on disk)."""
        self._f.close()
