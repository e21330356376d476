"""Channels the simulator writes only as a deterministic function of other channels.

A Teacher that reads such a channel as if it were an independent measurement counts
the same evidence twice (a torque that is exactly Kt x current doubles the weight of
every current anomaly), and some of them are oracles a real robot would not have (the
ratio torque / current reveals a motor's torque constant exactly). Each entry was
found by reading the simulator and verified on a simulated recording
(``docs/teachers.md`` gives the check):

``battery.power``
    written as ``battery.voltage x battery.current`` (the noisy readings); exact.
``wheel.<w>.torque`` (fl, fr, rl, rr)
    written as ``Kt x i``, the motor's torque constant times the armature current
    before the current sensor's noise: the current channel plus its noise removed.
``odom.v``, ``odom.w``
    written as linear combinations of the four encoder speeds, ``r (left + right) / 2``
    and ``r (right - left) / track``; exact.

Not duplicates, though derived: ``battery.soc`` (coulomb counting, the integral of
the noise-free current: a state no single sample of another channel gives), the
winding and pack temperatures (thermal states), ``wheel.<w>.voltage`` (the wheel
driver's PI output; a function of the commands' and encoders' whole history that
also clamps on the true speed) and ``gnss.speed`` / ``gnss.course`` (two views of one
noisy Doppler velocity). They are kept. ``gnss.hdop`` and ``gnss.fix`` follow from
the geometry of the satellites in view (recording format 2: a moving, occluded sky),
not from ``gnss.sats`` alone, and are kept too.

:func:`make_teacher <models.teacher.make_teacher>` builds every kind on
:func:`independent_channels` and wraps it in :class:`WithoutDuplicates`, which takes
the full recording and hands the Teacher only the independent columns.

Examples
--------
>>> independent_channels(("battery.current", "battery.power", "cmd.v"))
('battery.current', 'cmd.v')
>>> duplicate_reason("wheel.fl.torque").startswith("Kt x")
True
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from faultbed.models.teacher.artifact import MANIFEST, check_series, read_manifest, write_manifest

_WHEELS = ("fl", "fr", "rl", "rr")

#: (channel, why it is a duplicate), in the recording's order.
DUPLICATE_CHANNELS: tuple[tuple[str, str], ...] = (
    *(
        (f"wheel.{w}.torque", f"Kt x wheel.{w}.current (the current before its sensor noise)")
        for w in _WHEELS
    ),
    ("battery.power", "battery.voltage x battery.current, exactly"),
    ("odom.v", "wheel radius x mean of the four encoder speeds, exactly"),
    ("odom.w", "wheel radius x (right - left encoder speeds) / effective track, exactly"),
)
DUPLICATE_NAMES: frozenset[str] = frozenset(name for name, _ in DUPLICATE_CHANNELS)


def duplicate_reason(channel: str) -> str | None:
    """Why ``channel`` is a duplicate, or None when it is an independent channel."""
    return dict(DUPLICATE_CHANNELS).get(channel)


def independent_channels(channels: Sequence[str]) -> tuple[str, ...]:
    """``channels`` without the duplicates, order kept."""
    return tuple(c for c in channels if c not in DUPLICATE_NAMES)


class WithoutDuplicates:
    """A Teacher that takes recordings with all ``channels`` and sees only the
    independent ones.

    ``channels`` is the recording's channel list (what :meth:`fit` and :meth:`score`
    take); ``inner`` a Teacher built on :func:`independent_channels` of it. Every other
    attribute (``last_score_stats``, ``fit_seconds``, ...) is the inner Teacher's.
    :meth:`save` writes the inner Teacher and adds ``input_channels`` and
    ``dropped_channels`` to its manifest; :meth:`load` reads that back.
    """

    def __init__(self, inner: Any, channels: Sequence[str]) -> None:
        self.inner = inner
        self.channels = tuple(channels)
        kept = independent_channels(self.channels)
        if tuple(inner.channels) != kept:
            raise ValueError(
                f"{inner.kind} Teacher: its channels are not the independent channels "
                f"of the recording"
            )
        self.kind: str = inner.kind
        self.dropped = tuple(c for c in self.channels if c in DUPLICATE_NAMES)
        self._keep = np.array([i for i, c in enumerate(self.channels) if c not in DUPLICATE_NAMES])

    def __getattr__(self, name: str) -> Any:
        # Only called for attributes this wrapper lacks: the inner Teacher's.
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)

    @property
    def min_length(self) -> int:
        """The inner Teacher's shortest series."""
        return self.inner.min_length

    def _select(self, x: np.ndarray, what: str) -> np.ndarray:
        x = check_series(x, len(self.channels), 1, what)
        return x[:, self._keep]

    def fit(
        self,
        series: Sequence[np.ndarray],
        *,
        seed: int,
        time_budget_s: float | None = None,
        progress: bool = False,
    ) -> WithoutDuplicates:
        """Fit the inner Teacher on the independent columns of nominal series."""
        cols = [self._select(x, f"training series {i}") for i, x in enumerate(series)]
        self.inner.fit(cols, seed=seed, time_budget_s=time_budget_s, progress=progress)
        return self

    def channel_attribution(self, x: np.ndarray, **options: Any) -> np.ndarray:
        """(T, C) the inner Teacher's attribution on the whole recording's channels; a
        duplicate channel, which it never reads, gets 0."""
        inner = self.inner.channel_attribution(self._select(x, "series"), **options)
        out = np.zeros((inner.shape[0], len(self.channels)))
        out[:, self._keep] = inner
        return out

    def score(self, x: np.ndarray) -> np.ndarray:
        """The inner Teacher's (T,) score of the independent columns of ``x``."""
        return self.inner.score(self._select(x, "series"))

    def save(self, directory: Path) -> None:
        """Save the inner Teacher, then record the full input channels in its manifest."""
        directory = Path(directory)
        self.inner.save(directory)
        doc = json.loads((directory / MANIFEST).read_text())
        kind, channels = doc.pop("kind"), doc.pop("channels")
        doc.pop("format", None)
        doc.pop("version", None)
        doc["input_channels"] = list(self.channels)
        doc["dropped_channels"] = list(self.dropped)
        write_manifest(directory, kind, channels, **doc)

    @classmethod
    def wrap_loaded(cls, inner: Any, directory: Path) -> Any:
        """``inner`` (just loaded from ``directory``) wrapped again when its manifest
        names ``input_channels``; unchanged otherwise."""
        doc = read_manifest(Path(directory))
        if "input_channels" not in doc:
            return inner
        full = doc["input_channels"]
        path = Path(directory) / MANIFEST
        if not isinstance(full, list) or not all(isinstance(c, str) for c in full):
            raise ValueError(f"{path}: field 'input_channels' must be a list of channel names")
        if independent_channels(full) != tuple(inner.channels):
            raise ValueError(
                f"{path}: field 'input_channels' without the duplicate channels differs "
                f"from field 'channels'"
            )
        return cls(inner, full)
