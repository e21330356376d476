"""``imu_drift``: the IMU's gyro and accelerometer biases drift (usually on a ramp)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from faultbed.scenarios.faults.base import Fault, param, register_fault
from faultbed.scenarios.faults.draws import KindDraw, signed
from faultbed.sim.effects import Effects


@register_fault
@dataclass(frozen=True, kw_only=True)
class ImuDrift(Fault):
    """Extra IMU bias, gyro (rad/s) and accelerometer (m/s^2), body frame.

    Signature: ``imu.gyro.*`` and ``imu.accel.*`` shift by the bias times the level;
    with a ``ramp`` profile the bias grows linearly, as a thermal drift does.

    Examples
    --------
    >>> from faultbed.sim.effects import Effects
    >>> e = Effects()
    >>> ImuDrift(start=0, duration=1, gyro_bias_rad_s=(0, 0, 0.02)).apply(e, 0.5)
    >>> e.imu_gyro_bias.tolist()
    [0.0, 0.0, 0.01]
    """

    kind = "imu_drift"
    draws = KindDraw(
        {
            "gyro_bias_rad_s": (signed(0.0, 0.005), signed(0.0, 0.005), signed(0.01, 0.04)),
            "accel_bias_m_s2": (signed(0.1, 0.4), signed(0.1, 0.4), signed(0.0, 0.1)),
        }
    )

    gyro_bias_rad_s: tuple[float, float, float] = param(
        "vector3", unit="rad/s", doc="gyro bias at full level, x/y/z", default=(0.0, 0.0, 0.0)
    )
    accel_bias_m_s2: tuple[float, float, float] = param(
        "vector3",
        unit="m/s^2",
        doc="accelerometer bias at full level, x/y/z",
        default=(0.0, 0.0, 0.0),
    )

    def check(self) -> None:
        if not any(self.gyro_bias_rad_s) and not any(self.accel_bias_m_s2):
            raise ValueError(
                "parameters: imu_drift needs a non-zero gyro_bias_rad_s or accel_bias_m_s2"
            )

    def apply(self, effects: Effects, level: float) -> None:
        effects.imu_gyro_bias += level * np.asarray(self.gyro_bias_rad_s)
        effects.imu_accel_bias += level * np.asarray(self.accel_bias_m_s2)
