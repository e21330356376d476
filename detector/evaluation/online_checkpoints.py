"""Nothing of an interrupted ``faultbed eval --online`` is lost: its replays, kept.

An online evaluation is many replays, each one method instance driven over one stream
(the validation recordings, a test seed's faulty stream, its twins, the random-questions
runs). A :class:`CheckpointFolder` keeps each of them, so ``--resume`` goes on where a
crash, a kill or Ctrl-C stopped it, and gives the leaderboard an uninterrupted
evaluation gives:

- ``<row>/<replay>.done.npz`` when a replay ends: its scores, questions and number of
  answers. A resumed evaluation reads it instead of replaying.
- ``<row>/<replay>.part.npz`` inside a replay, at a mission seam, at most once every
  ``every_s`` seconds, for a method with the protocol's optional pair
  ``state_dict()`` / ``load_state_dict(state)``: the method's state, the operator's
  (its pending late answers and its random generator), the runner's position and the
  scores so far. A resumed evaluation builds a fresh instance, loads the state into it
  and goes on from that seam. A method without the pair resumes from its last
  finished replay.
- ``run.json``: the evaluation's fingerprint (the dataset's recordings by content, the
  methods, their options and the files that define them, the operator, the seed). A
  resume of another evaluation, or a fresh start over an interrupted one's
  checkpoints, is refused in one line.
  A method that fails (a ``ValueError`` naming its step) takes the checkpoints with it:
  they hold results of the code that failed.

A method's state is a mapping of names to arrays of numbers or strings (scalars are
kept as 0-d arrays); it is written with the online run's own checkpoint writer
(:func:`~faultbed.detector.online.journal.save_checkpoint`: atomic and durable) and
read back without pickle, so an object that needs pickle is refused when saved.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import re
import shutil
import sys
import time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from faultbed.detector.online.journal import load_checkpoint, save_checkpoint

from faultbed.files import FolderLock, write_text

__all__ = [
    "STATE_METHODS",
    "CheckpointFolder",
    "Halted",
    "Slot",
    "can_resume",
    "method_state",
    "source_sha256",
]

#: The protocol's optional pair: a method with both can be resumed inside a stream.
STATE_METHODS = ("state_dict", "load_state_dict")
FORMAT = "faultbed.online-eval-checkpoints"
#: The checkpoint folder's version (CHANGELOG.md); ``run.json`` records it.
VERSION = 1
_METHOD = "method."


def can_resume(method: Any) -> bool:
    """Whether ``method`` (a class or an instance) has the protocol's optional pair."""
    return all(callable(getattr(method, a, None)) for a in STATE_METHODS)


class Halted(Exception):
    """Raised right after a seam's checkpoint when a :class:`Slot` is told to halt
    there: how the resumability check stops a replay as a crash would."""


def method_state(state: Any, name: str) -> dict[str, np.ndarray]:
    """What a method's ``state_dict()`` returned, as arrays writable without pickle.

    Raises
    ------
    ValueError
        Naming the method and the entry when the state is not a mapping of names to
        arrays of numbers or strings.
    """
    if not isinstance(state, Mapping):
        raise ValueError(
            f"online method {name}: state_dict() returned {type(state).__name__}, "
            "not a mapping of names to arrays"
        )
    out: dict[str, np.ndarray] = {}
    for key, value in state.items():
        if not isinstance(key, str) or not key:
            raise ValueError(f"online method {name}: state_dict() has the key {key!r}")
        try:
            a = np.asarray(value)
        except Exception as exc:  # ragged lists and the like
            raise ValueError(
                f"online method {name}: state_dict()[{key!r}] is not an array ({exc})"
            ) from None
        if a.dtype.hasobject:
            raise ValueError(
                f"online method {name}: state_dict()[{key!r}] is not an array of numbers "
                f"or strings ({type(value).__name__}; it would need pickle)"
            )
        out[key] = a
    return out


def source_sha256(cls: type) -> str | None:
    """The sha256 of the file that defines ``cls`` (None for a class without one): a
    method edited after a crash is another evaluation, not one to resume."""
    path = getattr(sys.modules.get(cls.__module__), "__file__", None)
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest() if path else None
    except OSError:
        return None


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "-", text).strip("-").lower() or "x"


class Slot:
    """Where one replay is kept: its finished result, or its last seam."""

    def __init__(self, folder: Path, stem: str, every_s: float, halt: bool = False) -> None:
        self.done_path = folder / f"{stem}.done.npz"
        self.part_path = folder / f"{stem}.part.npz"
        self.every_s = float(every_s)
        self.halt = halt
        self._last = time.monotonic()

    def done(self) -> tuple[np.ndarray, np.ndarray, int] | None:
        """The finished replay's scores, asked mask and answers, if it finished."""
        if not self.done_path.is_file():
            return None
        arrays, meta = load_checkpoint(self.done_path)
        return arrays["score"], arrays["asked"], int(meta["delivered"])

    def save_done(self, score: np.ndarray, asked: np.ndarray, delivered: int) -> None:
        """Keep the finished replay and drop its seam checkpoint."""
        self.done_path.parent.mkdir(parents=True, exist_ok=True)
        save_checkpoint(self.done_path, {"score": score, "asked": asked}, {"delivered": delivered})
        self.part_path.unlink(missing_ok=True)

    def due(self) -> bool:
        """Whether a seam now should be checkpointed (``every_s`` since the last)."""
        return time.monotonic() - self._last >= self.every_s

    def part(self) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], dict[str, Any]] | None:
        """The last seam: the method's state, the runner's arrays and its metadata."""
        if not self.part_path.is_file():
            return None
        arrays, meta = load_checkpoint(self.part_path)
        state = {k[len(_METHOD) :]: v for k, v in arrays.items() if k.startswith(_METHOD)}
        runner = {k: v for k, v in arrays.items() if not k.startswith(_METHOD)}
        return state, runner, meta

    def save_part(
        self, state: Mapping[str, np.ndarray], runner: Mapping[str, np.ndarray], meta: dict
    ) -> None:
        """Keep a seam (atomically: the previous seam stays until this one is whole)."""
        self.part_path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {f"{_METHOD}{k}": v for k, v in state.items()}
        arrays.update(runner)
        save_checkpoint(self.part_path, arrays, meta)
        self._last = time.monotonic()
        if self.halt:
            raise Halted(str(self.part_path))


class CheckpointFolder:
    """The checkpoints of one online evaluation.

    Parameters
    ----------
    root : path
        The folder (``<out>/checkpoints`` from the command line).
    fingerprint : mapping
        What makes the evaluation itself (JSON-able); see the module notes.
    resume : bool
        Go on from the checkpoints in ``root``. Without it, ``root`` must hold none.
    every_s : float
        Seconds between two seam checkpoints of one replay.

    Raises
    ------
    ValueError
        ``resume`` without checkpoints, or with another evaluation's; checkpoints left
        by an interrupted evaluation and no ``resume``.
    """

    def __init__(
        self,
        root: str | Path,
        fingerprint: Mapping[str, Any],
        *,
        resume: bool = False,
        every_s: float = 60.0,
    ) -> None:
        if not np.isfinite(every_s) or every_s < 0:
            raise ValueError(f"checkpoint interval must be >= 0 seconds, got {every_s}")
        self.root = Path(root)
        self.every_s = float(every_s)
        doc = {
            "format": FORMAT,
            "version": VERSION,
            "fingerprint": json.loads(json.dumps(fingerprint, default=str)),
        }
        marker = self.root / "run.json"
        if marker.is_file():
            if not resume:
                raise ValueError(
                    f"{self.root}: holds the checkpoints of an interrupted evaluation; "
                    "--resume continues it (or remove the folder to start again)"
                )
            try:
                old = json.loads(marker.read_text())
            except (OSError, ValueError) as exc:
                raise ValueError(f"{marker}: not readable ({exc})") from None
            if old != doc:
                raise ValueError(
                    f"{marker}: these checkpoints are of another evaluation (other "
                    "recordings, methods, options, operator or seed); cannot resume"
                )
        elif resume:
            raise ValueError(f"--resume: no checkpoints of an evaluation in {self.root}")
        else:
            self.root.mkdir(parents=True, exist_ok=True)
            write_text(marker, json.dumps(doc, indent=1, sort_keys=True) + "\n")

    def slot(self, row: int, name: str, where: str) -> Slot:
        """The slot of row ``row`` (named ``name``) replayed over ``where``."""
        return Slot(self.root / f"{row}-{_slug(name)}", _slug(where), self.every_s)

    @contextlib.contextmanager
    def held(self, *, discard_on: type[BaseException] | tuple = ()) -> Iterator[CheckpointFolder]:
        """Hold the folder's lock inside (one evaluation at a time may write it), and
        remove every checkpoint when one of ``discard_on`` is raised (re-raised).

        Raises
        ------
        ValueError
            When another live process holds the folder.
        """
        lock = FolderLock(self.root / ".lock")
        lock.acquire()
        try:
            yield self
        except discard_on:
            self.remove()
            raise
        finally:
            lock.release()

    def remove(self) -> None:
        """Drop every checkpoint (the evaluation is complete and written)."""
        shutil.rmtree(self.root, ignore_errors=True)
