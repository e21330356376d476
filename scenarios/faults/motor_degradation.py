"""``motor_degradation``: one drive motor's winding resistance up, torque constant down."""

from __future__ import annotations

from dataclasses import dataclass

from faultbed.scenarios.faults.base import Fault, param, register_fault, scaled
from faultbed.scenarios.faults.draws import KindDraw, Uniform
from faultbed.sim.effects import WHEELS, Effects


@register_fault
@dataclass(frozen=True, kw_only=True)
class MotorDegradation(Fault):
    """A motor ageing: winding resistance up (x) and/or torque constant down (x).

    Signature: with a weaker torque constant the target motor draws more current for
    the same torque (``i = tau / kt``); with a higher resistance it dissipates more
    (temperature up) and, at the same driver voltage, gets less current and torque.

    Examples
    --------
    >>> from faultbed.sim.effects import Effects
    >>> e = Effects()
    >>> MotorDegradation(start=0, duration=1, target="fr", kt_scale=0.6).apply(e, 1.0)
    >>> e.motor_kt_scale.tolist(), e.motor_resistance_scale.tolist()
    ([1.0, 0.6, 1.0, 1.0], [1.0, 1.0, 1.0, 1.0])
    """

    kind = "motor_degradation"
    target_kind = "wheel"
    draws = KindDraw({"resistance_scale": Uniform(1.5, 3.0), "kt_scale": Uniform(0.6, 0.9)}, WHEELS)

    resistance_scale: float = param(
        unit="1", doc="factor on the winding resistance", default=1.0, low=1, high=10
    )
    kt_scale: float = param(
        unit="1", doc="factor on the torque / back-EMF constant", default=1.0, low=0.1, high=1
    )

    def check(self) -> None:
        if self.resistance_scale == 1.0 and self.kt_scale == 1.0:
            raise ValueError(
                "parameters: motor_degradation needs resistance_scale > 1 or kt_scale < 1"
            )

    def apply(self, effects: Effects, level: float) -> None:
        w = self.wheel()
        effects.motor_resistance_scale[w] = scaled(
            effects.motor_resistance_scale[w], self.resistance_scale, level
        )
        effects.motor_kt_scale[w] = scaled(effects.motor_kt_scale[w], self.kt_scale, level)
