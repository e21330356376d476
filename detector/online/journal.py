"""Interruption loses nothing: atomic checkpoints and a durable answer journal.

Two files in the run's output directory:

- ``checkpoint.npz``: the whole detector state every N steps (head ``w``, ``P``,
  ``sigma2``, the stream's last L samples, step index, random generator states,
  pending late answers; the per-step results so far are in the run's step log,
  synced before each checkpoint). Written with ``np.savez`` through
  :func:`faultbed.files.atomic_path` (temporary file in the same directory,
  ``fsync``, ``os.replace``, ``fsync`` of the directory): after a crash the
  file is either the previous checkpoint or the new one, never a torn mix. Loaded
  with ``allow_pickle=False``; a file of another format version is refused.
- ``answers.sqlite``: every operator answer, written *before* it is applied to the
  head (write-ahead), one transaction per answer, and, once the stream has ended, the
  channels each question and alarm pointed at (table ``hints``), SQLite in WAL mode with
  ``synchronous=FULL`` (each commit is fsync'ed). SQLite was chosen over a hand-made
  log because a torn last record after a kill is handled by SQLite itself (the
  uncommitted transaction is discarded) and a lookup by step is an indexed query.

``--resume`` loads the checkpoint (state after step ``c - 1``), then replays the
stream from step ``c``; every answer the operator gives there is looked up in the
journal first, and the journal's answer is the one applied (an operator that would
now answer differently is an error: it is not the same run). A run fingerprint
(student file, recordings, options) stored in both files refuses a resume of a
different run.

Examples
--------
>>> import tempfile, numpy as np
>>> d = tempfile.mkdtemp()
>>> save_checkpoint(f"{d}/c.npz", {"w": np.arange(3.0)}, {"step": 7})
>>> arrays, meta = load_checkpoint(f"{d}/c.npz")
>>> arrays["w"].tolist(), meta["step"]
([0.0, 1.0, 2.0], 7)
"""

from __future__ import annotations

import json
import os
import sqlite3
from pathlib import Path
from typing import Any

import numpy as np
from faultbed.detector.online.operators import Answer

from faultbed.files import atomic_path

__all__ = [
    "CHECKPOINT_FORMAT",
    "AnswerJournal",
    "load_checkpoint",
    "save_checkpoint",
]

CHECKPOINT_FORMAT = "faultbed.online-checkpoint"
CHECKPOINT_VERSION = 1
_META_KEY = "__meta__"


def save_checkpoint(
    path: str | os.PathLike, arrays: dict[str, np.ndarray], meta: dict[str, Any]
) -> None:
    """Write ``arrays`` and the JSON-able ``meta`` to ``path`` atomically and durably.

    Raises
    ------
    ValueError
        When an array has an object dtype (it would need pickle) or a name clashes.
    OSError
        Naming the path when it cannot be written.
    """
    path = Path(path)
    if _META_KEY in arrays:
        raise ValueError(f"checkpoint array name {_META_KEY!r} is reserved")
    payload: dict[str, Any] = {}
    for name, a in arrays.items():
        if not hasattr(a, "row_blocks"):  # SymmetricRows is written block by block
            a = np.asarray(a)
        if a.dtype == object:
            raise ValueError(f"checkpoint array {name!r} has an object dtype")
        payload[name] = a
    doc = {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, **meta}
    payload[_META_KEY] = np.array(json.dumps(doc, sort_keys=True))
    with atomic_path(path, what="a checkpoint", durable=True) as tmp, open(tmp, "wb") as f:
        _savez(f, payload)


def _savez(f: Any, payload: dict[str, Any]) -> None:
    """``np.savez(f, **payload)``, the same file, without its copies: numpy writes an
    array into a zip member 16 MiB at a time through a copy (P alone is 8 k^2 bytes);
    a C-contiguous array's own buffer is written here instead, and an object with
    ``row_blocks()`` (:class:`faultbed.models.rls.SymmetricRows`) one block of rows at
    a time, under the header of the array it stands for."""
    import zipfile

    fmt = np.lib.format
    with zipfile.ZipFile(f, mode="w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
        for name, a in payload.items():
            with zf.open(name + ".npy", "w", force_zip64=True) as member:
                if hasattr(a, "row_blocks"):
                    header = {
                        "descr": fmt.dtype_to_descr(np.dtype(a.dtype)),
                        "fortran_order": False,
                        "shape": tuple(a.shape),
                    }
                    fmt.write_array_header_1_0(member, header)
                    for block in a.row_blocks():
                        member.write(np.ascontiguousarray(block).reshape(-1).view(np.uint8))
                elif a.flags.c_contiguous and a.dtype.itemsize and not a.dtype.hasobject:
                    fmt.write_array_header_1_0(member, fmt.header_data_from_array_1_0(a))
                    member.write(a.reshape(-1).view(np.uint8))
                else:
                    fmt.write_array(member, a, allow_pickle=False)


def load_checkpoint(path: str | os.PathLike) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Read a checkpoint written by :func:`save_checkpoint` (no pickle, version checked).

    Raises
    ------
    OSError
        When the file is missing or unreadable.
    ValueError
        When it is not a faultbed checkpoint of this version.
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise OSError(f"{path}: no checkpoint there") from None
    except (PermissionError, IsADirectoryError) as exc:
        raise OSError(f"{path}: cannot read the checkpoint ({exc.strerror})") from None
    except Exception as exc:  # torn or foreign file: BadZipFile, EOFError, ValueError...
        raise ValueError(f"{path}: not a readable checkpoint ({type(exc).__name__})") from None
    raw = arrays.pop(_META_KEY, None)
    if raw is None:
        raise ValueError(f"{path}: not a faultbed checkpoint (no metadata)")
    try:
        meta = json.loads(str(raw))
    except json.JSONDecodeError:
        raise ValueError(f"{path}: checkpoint metadata is not JSON") from None
    if meta.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: not a faultbed checkpoint (format {meta.get('format')!r})")
    if meta.get("version") != CHECKPOINT_VERSION:
        raise ValueError(
            f"{path}: checkpoint version {meta.get('version')!r}, expected {CHECKPOINT_VERSION}"
        )
    return arrays, meta


class AnswerJournal:
    """Durable log of operator answers: SQLite, WAL, ``synchronous=FULL``.

    Parameters
    ----------
    path : path
        The database file (created if missing).
    fingerprint : str
        Identity of the run; a journal with another fingerprint is refused.

    Examples
    --------
    >>> import tempfile
    >>> j = AnswerJournal(tempfile.mkdtemp() + "/a.sqlite", fingerprint="run-1")
    >>> j.append(Answer(5, 5, 1.0)); j.lookup(5), j.lookup(6), len(j)
    (Answer(query_step=5, arrive_step=5, value=1.0), None, 1)
    >>> j.close()
    """

    def __init__(self, path: str | os.PathLike, *, fingerprint: str):
        self.path = Path(path)
        try:
            self._db = sqlite3.connect(self.path, isolation_level=None)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=FULL")
            self._db.execute("CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT)")
            self._db.execute(
                "CREATE TABLE IF NOT EXISTS answers ("
                "query_step INTEGER PRIMARY KEY, arrive_step INTEGER NOT NULL, "
                "value REAL NOT NULL)"
            )
            row = self._db.execute("SELECT value FROM meta WHERE key='fingerprint'").fetchone()
        except sqlite3.DatabaseError as exc:
            raise ValueError(f"{self.path}: not a usable answer journal ({exc})") from None
        if row is None:
            self._db.execute(
                "INSERT INTO meta (key, value) VALUES ('fingerprint', ?)", (fingerprint,)
            )
        elif row[0] != fingerprint:
            self._db.close()
            raise ValueError(
                f"{self.path}: the answer journal belongs to another run (different student, "
                "recordings or options)"
            )

    def append(self, answer: Answer) -> None:
        """Record one answer durably (one committed, fsync'ed transaction)."""
        try:
            self._db.execute(
                "INSERT INTO answers (query_step, arrive_step, value) VALUES (?, ?, ?)",
                (int(answer.query_step), int(answer.arrive_step), float(answer.value)),
            )
        except sqlite3.IntegrityError:
            raise ValueError(
                f"{self.path}: the journal already has an answer for step {answer.query_step}"
            ) from None

    def lookup(self, query_step: int) -> Answer | None:
        """The journaled answer to the question of ``query_step``, if any."""
        row = self._db.execute(
            "SELECT query_step, arrive_step, value FROM answers WHERE query_step = ?",
            (int(query_step),),
        ).fetchone()
        return None if row is None else Answer(int(row[0]), int(row[1]), float(row[2]))

    def all(self) -> list[Answer]:
        """Every journaled answer, in query order."""
        rows = self._db.execute(
            "SELECT query_step, arrive_step, value FROM answers ORDER BY query_step"
        ).fetchall()
        return [Answer(int(q), int(a), float(v)) for q, a, v in rows]

    def record_hints(self, rows: list[tuple[int, str, str]]) -> None:
        """Keep what each question and alarm pointed at: rows ``(step, event, hint)``,
        ``event`` ``"question"`` or ``"alarm"``, in the ``hints`` table; a rerun of the
        end of a resumed run writes the same rows again."""
        self._db.execute(
            "CREATE TABLE IF NOT EXISTS hints ("
            "step INTEGER NOT NULL, event TEXT NOT NULL, hint TEXT NOT NULL, "
            "PRIMARY KEY (step, event))"
        )
        self._db.execute("BEGIN")  # one transaction (one fsync) for the lot
        try:
            self._db.executemany(
                "INSERT OR REPLACE INTO hints (step, event, hint) VALUES (?, ?, ?)",
                [(int(q), str(e), str(h)) for q, e, h in rows],
            )
        except BaseException:
            self._db.execute("ROLLBACK")
            raise
        self._db.execute("COMMIT")

    def hints(self) -> list[tuple[int, str, str]]:
        """Every kept hint ``(step, event, hint)``, in step order (none before the end)."""
        try:
            rows = self._db.execute("SELECT step, event, hint FROM hints ORDER BY step, event")
        except sqlite3.OperationalError:  # no table: the run has not ended yet
            return []
        return [(int(q), str(e), str(h)) for q, e, h in rows.fetchall()]

    def __len__(self) -> int:
        return int(self._db.execute("SELECT COUNT(*) FROM answers").fetchone()[0])

    def close(self) -> None:
        """Close the database (everything appended is already on disk)."""
        self._db.close()

    def __enter__(self) -> AnswerJournal:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
