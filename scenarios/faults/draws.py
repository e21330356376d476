"""How simulation-driven augmentation draws a fault kind: ranges and targets.

A fault kind states its own draws as the class attribute ``draws`` (a
:class:`KindDraw`), beside the parameters it declares, so a new kind, a plugin's
included, is drawn by :mod:`faultbed.scenarios.augment` as soon as it is registered;
a kind whose ``draws`` is ``None`` is never drawn (it may still be excluded). The
ranges must lie inside the parameters' declared bounds, which the fault contract test
checks for every registered kind.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Uniform:
    """A parameter range: uniform in ``[low, high]``; ``signed`` adds a random sign.

    Examples
    --------
    >>> Uniform(2.0, 8.0, signed=True).describe()
    '±(2 to 8)'
    """

    low: float
    high: float
    signed: bool = False

    def draw(self, rng: np.random.Generator) -> float:
        """One value, rounded to 4 significant digits (a readable scenario)."""
        value = float(rng.uniform(self.low, self.high))
        if self.signed and rng.random() < 0.5:
            value = -value
        rounded = float(f"{value:.4g}")
        # Rounding must not leave the range (a bound may be a Param's bound).
        mag = min(max(abs(rounded), self.low), self.high)
        if not self.signed or mag == 0.0:
            return mag + 0.0  # never -0.0 in a scenario document
        return math.copysign(mag, rounded)

    def describe(self) -> str:
        """The range in words, as in the module's table."""
        text = f"{self.low:g} to {self.high:g}"
        return f"±({text})" if self.signed else text


@dataclass(frozen=True)
class KindDraw:
    """How one fault kind is drawn: a range per parameter, and its possible targets.

    A float parameter has one :class:`Uniform`, a ``vector3`` parameter a tuple of
    three; ``targets`` is empty for a kind that takes none.
    """

    parameters: Mapping[str, Uniform | tuple[Uniform, Uniform, Uniform]] = field(
        default_factory=dict
    )
    targets: tuple[str, ...] = ()

    def draw(self, rng: np.random.Generator) -> tuple[dict[str, Any], str | None]:
        """Parameters (as a scenario file writes them) and a target (or None)."""
        params: dict[str, Any] = {}
        for key, spec in self.parameters.items():
            if isinstance(spec, Uniform):
                params[key] = spec.draw(rng)
            else:
                params[key] = [u.draw(rng) for u in spec]
        target = self.targets[int(rng.integers(len(self.targets)))] if self.targets else None
        return params, target


def signed(low: float, high: float) -> Uniform:
    """A range whose sign is drawn too: ``±(low to high)``.

    Examples
    --------
    >>> signed(2, 8).describe()
    '±(2 to 8)'
    """
    return Uniform(low, high, signed=True)
