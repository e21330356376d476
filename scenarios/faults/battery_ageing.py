"""``battery_ageing``: the battery's internal resistance grows (ageing, a cold pack)."""

from __future__ import annotations

from dataclasses import dataclass

from faultbed.scenarios.faults.base import Fault, param, register_fault, scaled
from faultbed.scenarios.faults.draws import KindDraw, Uniform
from faultbed.sim.effects import Effects


@register_fault
@dataclass(frozen=True, kw_only=True)
class BatteryAgeing(Fault):
    """Battery internal resistance multiplied (an aged or cold pack).

    Signature: the terminal voltage sags more under load, by about
    ``(scale - 1) * R_internal * I``; the motor voltages follow it.

    Examples
    --------
    >>> from faultbed.sim.effects import Effects
    >>> e = Effects()
    >>> BatteryAgeing(start=0, duration=1, resistance_scale=3.0).apply(e, 0.5)
    >>> e.battery_resistance_scale
    2.0
    """

    kind = "battery_ageing"
    draws = KindDraw({"resistance_scale": Uniform(2.0, 6.0)})

    resistance_scale: float = param(
        unit="1", doc="factor on the internal resistance", low=1, high=50, low_open=True
    )

    def apply(self, effects: Effects, level: float) -> None:
        effects.battery_resistance_scale = scaled(
            effects.battery_resistance_scale, self.resistance_scale, level
        )
