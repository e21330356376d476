"""``gnss_multipath``: reflected signals bias the GNSS position (urban canyon)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from faultbed.scenarios.faults.base import Fault, param, register_fault
from faultbed.scenarios.faults.draws import KindDraw, signed
from faultbed.sim.effects import Effects


@register_fault
@dataclass(frozen=True, kw_only=True)
class GnssMultipath(Fault):
    """A position offset (m, east/north/up) on the reported GNSS fix.

    Signature: ``gnss.east/north/up`` jump by the offset against the true path (and
    against odometry) while fix, satellites and C/N0 look healthy.

    Examples
    --------
    >>> from faultbed.sim.effects import Effects
    >>> e = Effects()
    >>> GnssMultipath(start=0, duration=1, offset_m=(4.0, -2.0, 0.0)).apply(e, 1.0)
    >>> e.gnss_offset_enu.tolist()
    [4.0, -2.0, 0.0]
    """

    kind = "gnss_multipath"
    draws = KindDraw({"offset_m": (signed(2.0, 8.0), signed(2.0, 8.0), signed(0.0, 3.0))})

    offset_m: tuple[float, float, float] = param(
        "vector3", unit="m", doc="position offset at full level, east/north/up"
    )

    def check(self) -> None:
        if not any(self.offset_m):
            raise ValueError("parameters.offset_m: expected a non-zero offset")

    def apply(self, effects: Effects, level: float) -> None:
        effects.gnss_offset_enu += level * np.asarray(self.offset_m)
