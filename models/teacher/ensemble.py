"""The ensemble Teacher: TSPulse and PCA, each z-scored on nominal data, averaged.

Each member is fitted on the same series with the same seed; its combined score's
mean and standard deviation on its own held-out nominal data (kept by its
calibration) turn its score into a z-score, and the ensemble's score is the mean of
the members' z-scores. Saved as ``faultbed.json`` plus one sub-directory per member.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from faultbed.models.teacher.artifact import (
    check_channels,
    finite_scores,
    read_manifest,
    write_manifest,
)
from faultbed.models.teacher.pca import PCATeacher


class EnsembleTeacher:
    """Mean of z-scored TSPulse and PCA Teachers."""

    kind = "ensemble"

    def __init__(
        self,
        channels: Sequence[str],
        *,
        tspulse: dict[str, Any] | None = None,
        pca: dict[str, Any] | None = None,
        members: Sequence[Any] | None = None,
    ) -> None:
        self.channels = check_channels(channels)
        if members is None:
            from faultbed.models.teacher.tspulse import TSPulseTeacher

            members = (
                TSPulseTeacher(self.channels, **(tspulse or {})),
                PCATeacher(self.channels, **(pca or {})),
            )
        self.members = tuple(members)
        for m in self.members:
            if tuple(m.channels) != self.channels:
                raise ValueError(f"ensemble: member {m.kind!r} has other channels")
        self.last_score_stats: dict[str, float] = {}

    @property
    def min_length(self) -> int:
        """The longest window among the members."""
        return max(m.min_length for m in self.members)

    def fit(
        self,
        series: Sequence[np.ndarray],
        *,
        seed: int,
        time_budget_s: float | None = None,
        progress: bool = False,
    ) -> EnsembleTeacher:
        """Fit the cheap members first, then give TSPulse what is left of the budget."""
        t0 = time.perf_counter()
        for m in sorted(self.members, key=lambda m: m.kind == "tspulse"):
            left = (
                None
                if time_budget_s is None
                else max(time_budget_s - (time.perf_counter() - t0), 1.0)
            )
            m.fit(series, seed=seed, time_budget_s=left, progress=progress)
        return self

    def score(self, x: np.ndarray) -> np.ndarray:
        """Mean of the members' nominal z-scores."""
        t0 = time.perf_counter()
        parts = []
        for m in self.members:
            cal = m.calibration
            if cal is None:
                raise ValueError(f"ensemble: member {m.kind!r} is not fitted")
            parts.append((m.score(x) - cal.nominal_mean) / cal.nominal_std)
        dt = time.perf_counter() - t0
        n = float(np.asarray(x).shape[0] * len(self.channels))
        self.last_score_stats = {"channel_steps": n, "seconds": dt, "throughput": n / max(dt, 1e-9)}
        # (WORST_SCORE - mean) / std may overflow: still the worst, never NaN or 0.
        return finite_scores(np.mean(parts, axis=0))

    def save(self, directory: Path) -> None:
        """Write ``faultbed.json`` and one sub-directory per member."""
        directory = Path(directory)
        names = [m.kind for m in self.members]
        for m in self.members:
            m.save(directory / m.kind)
        write_manifest(directory, self.kind, self.channels, members=names)

    @classmethod
    def load(cls, directory: Path) -> EnsembleTeacher:
        """Load an ensemble saved by :meth:`save`."""
        from faultbed.models.teacher import load_teacher

        directory = Path(directory)
        doc = read_manifest(directory, cls.kind)
        names = doc.get("members")
        if (
            not isinstance(names, list)
            or not names
            or not all(n in ("tspulse", "pca") for n in names)
        ):
            raise ValueError(
                f"{directory / 'faultbed.json'}: field 'members' is invalid: {names!r}"
            )
        members = [load_teacher(directory / n) for n in names]
        return cls(doc["channels"], members=members)
