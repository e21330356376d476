"""``power_drain``: a parasitic resistor across the battery terminals."""

from __future__ import annotations

from dataclasses import dataclass

from faultbed.scenarios.faults.base import Fault, param, register_fault
from faultbed.scenarios.faults.draws import KindDraw, Uniform
from faultbed.sim.effects import Effects


@register_fault
@dataclass(frozen=True, kw_only=True)
class PowerDrain(Fault):
    """Parasitic resistor (ohm) across the battery: about V / R amperes extra.

    Signature: battery current up by ``V / R`` and power by ``V^2 / R``, terminal
    voltage sags a little more, state of charge falls faster; wheel channels unchanged.
    A ramp lowers the resistance's conductance from 0 to ``1 / R``.

    Examples
    --------
    >>> from faultbed.sim.effects import Effects
    >>> e = Effects()
    >>> PowerDrain(start=0, duration=1, resistance_ohm=5.0).apply(e, 1.0)
    >>> e.parasitic_conductance
    0.2
    """

    kind = "power_drain"
    draws = KindDraw({"resistance_ohm": Uniform(5.0, 12.0)})

    resistance_ohm: float = param(
        unit="ohm", doc="parasitic resistance across the battery", low=0, low_open=True
    )

    def apply(self, effects: Effects, level: float) -> None:
        effects.parasitic_conductance += level / self.resistance_ohm
