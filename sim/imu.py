"""IMU: accelerometer, gyro and attitude, from MuJoCo sensors with noise and bias.

The simulator averages MuJoCo's ``accelerometer`` (specific force, +9.81 m/s^2 up at
rest) and ``gyro`` readings over the physics substeps of each 50 Hz sample, as an
IMU's anti-alias filter and decimation do. This model adds a turn-on bias drawn per
mission, white noise, a fault's extra bias, and an attitude filter's errors: roll and
pitch are levelled from the accelerometer (an accelerometer bias tilts them, a gyro
bias offsets them by bias x filter time constant), yaw has no absolute reference and
integrates the gyro's uncorrected bias on top of a slow random drift.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from faultbed.sim.effects import as_floats
from faultbed.sim.noise import NormalRows

from faultbed.clock import SAMPLE_PERIOD_S

GRAVITY = 9.81


@dataclass(frozen=True)
class ImuParams:
    """Noise levels of the IMU (per 50 Hz sample, after averaging)."""

    accel_noise: float = 0.04  # m/s^2
    gyro_noise: float = 0.003  # rad/s
    accel_bias_sd: float = 0.03  # turn-on bias, m/s^2
    gyro_bias_sd: float = 0.002  # turn-on bias, rad/s
    tilt_noise: float = 0.001  # rad
    yaw_noise: float = 0.002  # rad
    yaw_drift_sd: float = 0.01  # rad, stationary s.d. of the slow yaw error
    yaw_drift_tau: float = 300.0  # s
    filter_tau: float = 2.0  # s, time constant of the tilt filter

    def as_dict(self) -> dict[str, float]:
        """Plain dict for the recording's metadata."""
        return asdict(self)


def quat_to_euler(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """ZYX Euler angles (roll, pitch, yaw) of a unit quaternion.

    Examples
    --------
    >>> [round(a, 6) for a in quat_to_euler(math.cos(0.25), 0.0, 0.0, math.sin(0.25))]
    [0.0, 0.0, 0.5]
    """
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = 2.0 * (w * y - z * x)
    pitch = math.asin(1.0 if s > 1.0 else (-1.0 if s < -1.0 else s))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


class Imu:
    """Turns averaged MuJoCo readings into the nine ``imu.*`` channel values."""

    def __init__(
        self, rng: np.random.Generator, params: ImuParams | None = None, dt: float = SAMPLE_PERIOD_S
    ):
        self.p = p = params or ImuParams()
        self.dt = dt
        self.accel_bias = (rng.standard_normal(3) * p.accel_bias_sd).tolist()
        self.gyro_bias = (rng.standard_normal(3) * p.gyro_bias_sd).tolist()
        self.yaw_drift = float(rng.standard_normal() * p.yaw_drift_sd)
        self._noise = NormalRows(rng, 10)
        self._a = math.exp(-dt / p.yaw_drift_tau)
        self._b = p.yaw_drift_sd * math.sqrt(1.0 - self._a * self._a)
        self._f = 1.0 - math.exp(-dt / p.filter_tau)
        self.roll_err = 0.0
        self.pitch_err = 0.0
        self.yaw_int = 0.0

    def sample(
        self,
        accel: list[float],
        gyro: list[float],
        quat: list[float],
        extra_accel_bias,
        extra_gyro_bias,
    ) -> list[float]:
        """Channel values ``[ax, ay, az, gx, gy, gz, roll, pitch, yaw]``.

        ``accel`` and ``gyro`` are substep averages in the body frame; ``quat`` the
        true attitude (w, x, y, z); the extra biases come from the effects.
        """
        p = self.p
        n = self._noise.next()
        ab, gb = self.accel_bias, self.gyro_bias
        ebx, eby, ebz = as_floats(extra_accel_bias)
        egx, egy, egz = as_floats(extra_gyro_bias)
        ax = accel[0] + ab[0] + ebx + p.accel_noise * n[0]
        ay = accel[1] + ab[1] + eby + p.accel_noise * n[1]
        az = accel[2] + ab[2] + ebz + p.accel_noise * n[2]
        gx = gyro[0] + gb[0] + egx + p.gyro_noise * n[3]
        gy = gyro[1] + gb[1] + egy + p.gyro_noise * n[4]
        gz = gyro[2] + gb[2] + egz + p.gyro_noise * n[5]
        # The attitude filter knows the turn-on bias (calibrated), not a fault's bias.
        f = self._f
        self.roll_err += f * ((eby / GRAVITY + egx * p.filter_tau) - self.roll_err)
        self.pitch_err += f * ((-ebx / GRAVITY + egy * p.filter_tau) - self.pitch_err)
        self.yaw_int += egz * self.dt
        self.yaw_drift = self._a * self.yaw_drift + self._b * n[9]
        roll, pitch, yaw = quat_to_euler(quat[0], quat[1], quat[2], quat[3])
        roll += self.roll_err + p.tilt_noise * n[6]
        pitch += self.pitch_err + p.tilt_noise * n[7]
        yaw = _wrap(yaw + self.yaw_drift + self.yaw_int + p.yaw_noise * n[8])
        return [ax, ay, az, gx, gy, gz, roll, pitch, yaw]


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi
