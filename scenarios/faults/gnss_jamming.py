"""``gnss_jamming``: the received GNSS signal drowned (jammer, foil over the antenna)."""

from __future__ import annotations

from dataclasses import dataclass

from faultbed.scenarios.faults.base import Fault, param, register_fault
from faultbed.scenarios.faults.draws import KindDraw, Uniform
from faultbed.sim.effects import Effects


@register_fault
@dataclass(frozen=True, kw_only=True)
class GnssJamming(Fault):
    """C/N0 suppression (dB): fewer satellites, higher HDOP and error, then no fix.

    Signature: ``gnss.cn0`` down by about the suppression, ``gnss.sats`` down,
    ``gnss.hdop`` (the remaining satellites are the high ones, clustered overhead) and
    the position error up; past roughly 20-25 dB the fix degrades to 2-D and then is
    lost (position, speed, course and HDOP NaN, ``gnss.fix`` 0). Physics channels are
    unchanged.

    Examples
    --------
    >>> from faultbed.sim.effects import Effects
    >>> e = Effects()
    >>> GnssJamming(start=0, duration=1, suppression_db=30.0).apply(e, 0.5)
    >>> e.gnss_cn0_suppression_db
    15.0
    """

    kind = "gnss_jamming"
    draws = KindDraw({"suppression_db": Uniform(15.0, 40.0)})

    suppression_db: float = param(
        unit="dB", doc="drop of carrier-to-noise density", low=0, low_open=True, high=60
    )

    def apply(self, effects: Effects, level: float) -> None:
        effects.gnss_cn0_suppression_db += level * self.suppression_db
