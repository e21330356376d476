"""Pedestrians in a public place: encounters that make the robot stop or swerve.

Encounters arrive as a Poisson process. A *stop* holds the robot for a few seconds
(someone crossing in front); a *swerve* slows it and steers it aside and back (an
S-shaped detour around someone). The follower applies the returned speed factor and
yaw-rate offset before its own acceleration limits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Encounter:
    """One pedestrian encounter."""

    start: float
    duration: float
    kind: str  # "stop" or "swerve"
    side: float  # +1 swerve left first, -1 right first

    def as_dict(self) -> dict:
        """Plain dict for the recording's metadata."""
        return {
            "start": round(self.start, 3),
            "duration": round(self.duration, 3),
            "kind": self.kind,
            "side": self.side,
        }


class Pedestrians:
    """The encounters of one mission and their effect on the command.

    Examples
    --------
    >>> import numpy as np
    >>> p = Pedestrians.generate(np.random.default_rng(0), rate_per_min=6, duration_s=120)
    >>> len(p.encounters) > 0
    True
    >>> Pedestrians([]).modifiers(3.0)
    (1.0, 0.0)
    """

    SWERVE_RATE = 0.4  # rad/s yaw-rate offset of a swerve

    def __init__(self, encounters: list[Encounter]):
        self.encounters = sorted(encounters, key=lambda e: e.start)
        self._i = 0

    @classmethod
    def generate(
        cls, rng: np.random.Generator, rate_per_min: float, duration_s: float
    ) -> Pedestrians:
        """Draw encounters over the mission (none in the first 3 s)."""
        out: list[Encounter] = []
        if rate_per_min <= 0:
            return cls(out)
        mean_gap = 60.0 / rate_per_min
        t = 3.0
        # Draw in fixed blocks so the count of encounters never shifts other draws.
        while True:
            gap, kind, dur, side = rng.uniform(size=4)
            t += -mean_gap * np.log1p(-gap)
            if t >= duration_s:
                break
            if kind < 0.5:
                out.append(Encounter(float(t), 2.0 + 4.0 * float(dur), "stop", 1.0))
                t += 2.0 + 4.0 * float(dur)
            else:
                out.append(
                    Encounter(
                        float(t), 2.0 + 2.0 * float(dur), "swerve", 1.0 if side < 0.5 else -1.0
                    )
                )
                t += 2.0 + 2.0 * float(dur)
        return cls(out)

    def modifiers(self, t: float) -> tuple[float, float]:
        """``(speed_factor, yaw_offset)`` at time ``t`` (call with increasing t)."""
        enc = self.encounters
        while self._i < len(enc) and enc[self._i].start + enc[self._i].duration <= t:
            self._i += 1
        if self._i >= len(enc) or enc[self._i].start > t:
            return 1.0, 0.0
        e = enc[self._i]
        if e.kind == "stop":
            return 0.0, 0.0
        first_half = (t - e.start) < 0.5 * e.duration
        return 0.6, self.SWERVE_RATE * e.side * (1.0 if first_half else -1.0)
