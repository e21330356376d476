"""Tyre faults on one wheel: ``tyre_grip_loss`` (friction) and ``tyre_deflation`` (radius)."""

from __future__ import annotations

from dataclasses import dataclass

from faultbed.scenarios.faults.base import Fault, param, register_fault, scaled
from faultbed.scenarios.faults.draws import KindDraw, Uniform
from faultbed.sim.effects import WHEELS, Effects


@register_fault
@dataclass(frozen=True, kw_only=True)
class TyreGripLoss(Fault):
    """One tyre's friction with the ground scaled down (worn tread, oil, ice).

    Signature: the target wheel slips: its speed departs from the others' under
    torque, odometry disagrees with GNSS speed, yaw rate shows a pull to one side.

    Examples
    --------
    >>> from faultbed.sim.effects import Effects
    >>> e = Effects()
    >>> TyreGripLoss(start=0, duration=1, target="rl", friction_scale=0.2).apply(e, 1.0)
    >>> e.wheel_friction_scale.tolist()
    [1.0, 1.0, 0.2, 1.0]
    """

    kind = "tyre_grip_loss"
    target_kind = "wheel"
    draws = KindDraw({"friction_scale": Uniform(0.2, 0.6)}, WHEELS)

    friction_scale: float = param(
        unit="1",
        doc="remaining fraction of the tyre's friction",
        low=0,
        high=1,
        low_open=True,
        high_open=True,
    )

    def apply(self, effects: Effects, level: float) -> None:
        w = self.wheel()
        effects.wheel_friction_scale[w] = scaled(
            effects.wheel_friction_scale[w], self.friction_scale, level
        )


@register_fault
@dataclass(frozen=True, kw_only=True)
class TyreDeflation(Fault):
    """One tyre deflating: its rolling radius scaled down (a slow puncture).

    Signature: the target wheel turns faster for the same ground speed, so encoder
    odometry over-reads the speed against GNSS, and the controller corrects a steady
    pull towards the deflated side.

    Examples
    --------
    >>> from faultbed.sim.effects import Effects
    >>> e = Effects()
    >>> TyreDeflation(start=0, duration=1, target="fl", radius_scale=0.9).apply(e, 0.5)
    >>> round(float(e.wheel_radius_scale[0]), 3)
    0.95
    """

    kind = "tyre_deflation"
    target_kind = "wheel"
    draws = KindDraw({"radius_scale": Uniform(0.8, 0.95)}, WHEELS)

    radius_scale: float = param(
        unit="1",
        doc="rolling radius as a fraction of nominal",
        low=0.5,
        high=1,
        high_open=True,
    )

    def apply(self, effects: Effects, level: float) -> None:
        w = self.wheel()
        effects.wheel_radius_scale[w] = scaled(
            effects.wheel_radius_scale[w], self.radius_scale, level
        )
