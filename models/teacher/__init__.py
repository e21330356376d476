"""Teachers: offline models that score every step of a recording.

A Teacher is fitted on unlabeled nominal (T, C) arrays and scores any (T, C) array with
the same channels, one finite value per step, higher meaning more anomalous. Four
kinds are built in, behind one interface (:class:`Teacher`); more are one class and
one :func:`register_teacher` away (:mod:`faultbed.models.teacher.registry`):

``tspulse`` (default, :mod:`faultbed.models.teacher.tspulse`)
    TSPulse from granite-tsfm, from local pretrained weights or fitted from scratch
    with its own masked-reconstruction objective; torch is imported only there.
``pca`` (:mod:`faultbed.models.teacher.pca`)
    the classical reference: windowed PCA reconstruction.
``ensemble`` (:mod:`faultbed.models.teacher.ensemble`)
    the mean of both, each z-scored on held-out nominal data.
``residual`` (:mod:`faultbed.models.teacher.residual`)
    physics residuals (power balance, battery model, motor laws, odometry against
    gyro and GNSS) identified by least squares on nominal data.

The first three scale channels globally and calibrate errors per channel on held-out
nominal data; all of them save to a directory with a ``faultbed.json`` manifest.
No Teacher reads the channels the simulator writes as pure duplicates of others
(:mod:`faultbed.models.teacher.duplicates`): :func:`make_teacher` builds the Teacher on the
independent channels and wraps it so that it still takes whole recordings.

Examples
--------
>>> import numpy as np
>>> x = np.random.default_rng(0).normal(size=(400, 2))
>>> t = make_teacher("pca", ("a", "b"), window=8).fit([x], seed=0)
>>> isinstance(t, Teacher), t.score(x).shape
(True, (400,))
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
from faultbed.models.teacher.artifact import read_manifest
from faultbed.models.teacher.duplicates import (
    DUPLICATE_CHANNELS,
    WithoutDuplicates,
    independent_channels,
)
from faultbed.models.teacher.registry import (
    ENTRY_POINT_GROUP,
    register_teacher,
    teacher_class,
    teacher_kinds,
)


@runtime_checkable
class Teacher(Protocol):
    """What every Teacher offers."""

    kind: str
    channels: tuple[str, ...]

    @property
    def min_length(self) -> int:
        """Shortest series it can fit on or score (its window)."""
        ...

    def fit(
        self,
        series: Sequence[np.ndarray],
        *,
        seed: int,
        time_budget_s: float | None = None,
        progress: bool = False,
    ) -> Teacher:
        """Fit on nominal (T, C) series; returns self."""
        ...

    def score(self, x: np.ndarray) -> np.ndarray:
        """(T,) float64 score of a (T, C) series; finite; higher = more anomalous."""
        ...

    def save(self, directory: Path) -> None:
        """Write the fitted Teacher into ``directory``."""
        ...

    @classmethod
    def load(cls, directory: Path) -> Teacher:
        """Read a Teacher written by :meth:`save`."""
        ...


def make_teacher(name: str, channels: Sequence[str], **cfg: Any) -> Teacher:
    """A new, unfitted Teacher of kind ``name`` for ``channels``; ``cfg`` goes to its class.

    ``name`` is any registered kind (:func:`teacher_kinds`, :func:`register_teacher`).
    When ``channels`` hold duplicate channels (:data:`DUPLICATE_CHANNELS`) the Teacher
    is built on the others and wrapped in :class:`WithoutDuplicates`: it still takes
    (T, len(channels)) arrays, and never reads the duplicates.
    """
    cls = teacher_class(name)
    channels = tuple(channels)
    kept = independent_channels(channels)
    if not kept:
        raise ValueError("every channel given is a duplicate channel; nothing left to read")
    teacher = cls(kept, **cfg)
    return teacher if kept == channels else WithoutDuplicates(teacher, channels)


def load_teacher(directory: Path) -> Teacher:
    """Load any Teacher directory written by ``save``, whatever its (registered) kind."""
    doc = read_manifest(Path(directory))
    kind = doc.get("kind")
    if not isinstance(kind, str) or kind not in teacher_kinds():
        raise ValueError(f"{Path(directory) / 'faultbed.json'}: unknown Teacher kind {kind!r}")
    inner = teacher_class(kind).load(Path(directory))
    return WithoutDuplicates.wrap_loaded(inner, Path(directory))


__all__ = [
    "DUPLICATE_CHANNELS",
    "ENTRY_POINT_GROUP",
    "Teacher",
    "WithoutDuplicates",
    "independent_channels",
    "load_teacher",
    "make_teacher",
    "register_teacher",
    "teacher_class",
    "teacher_kinds",
]
