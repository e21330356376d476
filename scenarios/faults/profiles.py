"""Onset profiles: how a fault's level evolves inside its window.

A fault acts on the window ``[start, start + duration)``. Its profile maps a time to a
level in ``[0, 1]``:

- ``abrupt``: 1 over the whole window;
- ``ramp``: incipient, rising linearly from 0 at ``start`` to 1 at ``start + ramp_s``,
  then 1 until the end. The level is exactly 0 *at* ``start``, so the first sample
  with an effect (and a label) is the first one after ``start``;
- ``intermittent``: on/off with period ``period_s``; on for the first
  ``duty * period_s`` seconds of each period (the first period starts on), at level 1.

Levels are exactly 0 outside the window and wherever the fault has no effect, which is
what makes the recording's label exact to the sample. Boundaries are compared with a
tolerance of :data:`TIME_EPS` seconds so that a boundary written as a decimal number
of seconds (``12.34``) and a sample time computed as ``0.02 * k`` agree although
neither is exact in binary floating point: a sample within ``TIME_EPS`` of a boundary
counts as lying on it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

# Far below the 20 ms sample spacing, far above float64 rounding of t = 0.02 k.
TIME_EPS = 1e-9


@dataclass(frozen=True)
class Profile:
    """Base of the onset profiles; ``level(u)`` takes ``u = t - start``."""

    name: ClassVar[str] = ""

    def level(self, u: float) -> float:  # pragma: no cover - abstract
        """Level at ``u`` seconds after the window start, ``0 <= u < duration``."""
        raise NotImplementedError

    def parameters(self) -> dict[str, float]:
        """The profile's own parameters, for metadata."""
        return {}

    def check(self, duration: float) -> None:
        """Raise ``ValueError`` naming the field when the profile cannot fit."""


@dataclass(frozen=True)
class Abrupt(Profile):
    """Full level from the first sample of the window to the last.

    Examples
    --------
    >>> Abrupt().level(0.0), Abrupt().level(5.0)
    (1.0, 1.0)
    """

    name: ClassVar[str] = "abrupt"

    def level(self, u: float) -> float:
        return 1.0


@dataclass(frozen=True)
class Ramp(Profile):
    """Linear rise from 0 at the window start to 1 after ``ramp_s`` seconds.

    Examples
    --------
    >>> r = Ramp(ramp_s=10.0)
    >>> r.level(0.0), r.level(2.5), r.level(10.0), r.level(30.0)
    (0.0, 0.25, 1.0, 1.0)
    """

    ramp_s: float
    name: ClassVar[str] = "ramp"

    def level(self, u: float) -> float:
        if u <= TIME_EPS:
            return 0.0
        return min(1.0, u / self.ramp_s)

    def parameters(self) -> dict[str, float]:
        return {"ramp_s": self.ramp_s}

    def check(self, duration: float) -> None:
        if not (self.ramp_s > 0 and math.isfinite(self.ramp_s)):
            raise ValueError(f"ramp_s: expected a positive number of seconds, got {self.ramp_s}")


@dataclass(frozen=True)
class Intermittent(Profile):
    """On for ``duty * period_s`` seconds at the start of every period, then off.

    Examples
    --------
    >>> p = Intermittent(period_s=2.0, duty=0.25)
    >>> [p.level(u) for u in (0.0, 0.48, 0.5, 1.98, 2.0)]
    [1.0, 1.0, 0.0, 0.0, 1.0]
    """

    period_s: float
    duty: float
    name: ClassVar[str] = "intermittent"

    def level(self, u: float) -> float:
        # Shift by TIME_EPS so that a sample on a phase boundary falls after it.
        phase = math.fmod(u + TIME_EPS, self.period_s)
        return 1.0 if phase < self.duty * self.period_s else 0.0

    def parameters(self) -> dict[str, float]:
        return {"period_s": self.period_s, "duty": self.duty}

    def check(self, duration: float) -> None:
        if not (self.period_s > 0 and math.isfinite(self.period_s)):
            raise ValueError(
                f"period_s: expected a positive number of seconds, got {self.period_s}"
            )
        if not (0.0 < self.duty <= 1.0):
            raise ValueError(f"duty: expected a fraction in (0, 1], got {self.duty}")


PROFILES: dict[str, type[Profile]] = {p.name: p for p in (Abrupt, Ramp, Intermittent)}


def make_profile(
    name: str,
    *,
    ramp_s: float | None = None,
    period_s: float | None = None,
    duty: float | None = None,
) -> Profile:
    """Build a profile by name from its parameters.

    Raises
    ------
    ValueError
        Unknown profile name (the known ones are listed), a missing parameter, or a
        parameter that belongs to another profile.

    Examples
    --------
    >>> make_profile("ramp", ramp_s=5.0)
    Ramp(ramp_s=5.0)
    """
    given = {"ramp_s": ramp_s, "period_s": period_s, "duty": duty}
    needs = {"abrupt": (), "ramp": ("ramp_s",), "intermittent": ("period_s", "duty")}
    if name not in needs:
        raise ValueError(f"profile: unknown profile {name!r}; expected one of {', '.join(needs)}")
    for key, value in given.items():
        if key in needs[name] and value is None:
            raise ValueError(f"{key}: missing, profile {name!r} needs {', '.join(needs[name])}")
        if key not in needs[name] and value is not None:
            raise ValueError(f"{key}: not a parameter of profile {name!r}")
    args = {k: float(given[k]) for k in needs[name]}
    return PROFILES[name](**args)
