"""``sensor_freeze``: channels stuck at their last value (a hung sensor driver)."""

from __future__ import annotations

from dataclasses import dataclass

from faultbed.scenarios.faults.base import Fault, register_fault
from faultbed.scenarios.faults.draws import KindDraw
from faultbed.sim.effects import WHEELS, Effects

#: The channel groups augmentation freezes (one drawn per copy).
FREEZE_TARGETS: tuple[str, ...] = (
    "imu.gyro.*",
    "imu.accel.*",
    "imu.orient.*",
    *(f"wheel.{w}.speed" for w in WHEELS),
    "battery.voltage",
    "battery.current",
)


@register_fault
@dataclass(frozen=True, kw_only=True)
class SensorFreeze(Fault):
    """The target channels hold their last value (target: a name or a glob).

    Signature: the frozen channels are constant over the window (zero variance) at the
    value of the last sample before it, while correlated channels keep moving.

    Examples
    --------
    >>> from faultbed.sim.effects import Effects
    >>> e = Effects()
    >>> SensorFreeze(start=0, duration=1, target="imu.gyro.*").apply(e, 1.0)
    >>> sorted(e.frozen_channels)
    ['imu.gyro.x', 'imu.gyro.y', 'imu.gyro.z']
    """

    kind = "sensor_freeze"
    target_kind = "channel"
    draws = KindDraw({}, FREEZE_TARGETS)

    def apply(self, effects: Effects, level: float) -> None:
        effects.frozen_channels.update(self.channels())
