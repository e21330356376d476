"""``overload``: extra payload mass, optionally off-centre (a person climbing in)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from faultbed.scenarios.faults.base import Fault, param, register_fault
from faultbed.scenarios.faults.draws import KindDraw, Uniform, signed
from faultbed.sim.effects import Effects


@register_fault
@dataclass(frozen=True, kw_only=True)
class Overload(Fault):
    """Extra payload mass (kg) with an optional centre-of-mass offset (m).

    Signature: more motor current and battery power for the same motion, slower
    acceleration, a shifted attitude and IMU response when the mass is off-centre.

    Examples
    --------
    >>> from faultbed.sim.effects import Effects
    >>> e = Effects()
    >>> Overload(start=0, duration=1, mass_kg=40.0).apply(e, 0.5)
    >>> e.payload_extra_kg
    20.0
    """

    kind = "overload"
    draws = KindDraw(
        {
            "mass_kg": Uniform(15.0, 40.0),
            "com_offset_m": (signed(0.0, 0.15), signed(0.0, 0.1), Uniform(0.0, 0.1)),
        }
    )

    mass_kg: float = param(unit="kg", doc="extra payload mass", low=0, low_open=True)
    com_offset_m: tuple[float, float, float] = param(
        "vector3",
        unit="m",
        doc="shift of the payload's centre of mass, chassis frame x/y/z",
        default=(0.0, 0.0, 0.0),
    )

    def apply(self, effects: Effects, level: float) -> None:
        effects.payload_extra_kg += level * self.mass_kg
        effects.payload_com_offset += level * np.asarray(self.com_offset_m)
