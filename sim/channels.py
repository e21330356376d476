"""The 50 Hz channels the simulated robot records, in recording column order.

Names are the recording contract (docs/recording-format.md) and stay stable; more may
be appended. A channel with ``may_be_nan`` reads NaN at samples where it has no valid
value, and its ``nan_when`` says when that is (GNSS position, speed, course and HDOP without a fix,
``gnss.fix == 0``; the mean C/N0 with no satellite in line of sight). No channel
ever holds a sentinel value in place of a missing one; every other channel is
always finite.
"""

from __future__ import annotations

from typing import NamedTuple

from faultbed.sim.effects import WHEELS


class ChannelSpec(NamedTuple):
    """One recorded channel: name, unit, a one-line description, when it may be NaN.

    ``nan_when`` is empty for a channel that is always finite; otherwise it names the
    condition under which the channel has no value (and reads NaN).
    """

    name: str
    unit: str
    description: str
    may_be_nan: bool = False
    nan_when: str = ""


NO_FIX = "no GNSS fix (gnss.fix == 0)"
NO_SKY = "no satellite in line of sight"


_WHEEL_NAMES = {"fl": "front-left", "fr": "front-right", "rl": "rear-left", "rr": "rear-right"}


def _wheel_channels() -> list[ChannelSpec]:
    out = []
    for w in WHEELS:
        side = _WHEEL_NAMES[w]
        out += [
            ChannelSpec(f"wheel.{w}.speed", "rad/s", f"{side} wheel angular speed (encoder)"),
            ChannelSpec(f"wheel.{w}.current", "A", f"{side} motor armature current"),
            ChannelSpec(f"wheel.{w}.voltage", "V", f"{side} motor terminal voltage (driver)"),
            ChannelSpec(f"wheel.{w}.torque", "N·m", f"{side} motor torque at the wheel"),
            ChannelSpec(f"wheel.{w}.temp", "°C", f"{side} motor winding temperature"),
        ]
    return out


CHANNELS: tuple[ChannelSpec, ...] = (
    *_wheel_channels(),
    ChannelSpec("battery.voltage", "V", "battery terminal voltage"),
    ChannelSpec("battery.current", "A", "battery discharge current (positive out)"),
    ChannelSpec("battery.soc", "1", "battery state of charge, 0..1"),
    ChannelSpec("battery.power", "W", "battery output power (voltage x current)"),
    ChannelSpec("battery.temp", "°C", "battery pack temperature"),
    ChannelSpec("imu.accel.x", "m/s^2", "specific force, body x (forward)"),
    ChannelSpec("imu.accel.y", "m/s^2", "specific force, body y (left)"),
    ChannelSpec("imu.accel.z", "m/s^2", "specific force, body z (up; +9.81 at rest)"),
    ChannelSpec("imu.gyro.x", "rad/s", "angular rate about body x (roll rate)"),
    ChannelSpec("imu.gyro.y", "rad/s", "angular rate about body y (pitch rate)"),
    ChannelSpec("imu.gyro.z", "rad/s", "angular rate about body z (yaw rate)"),
    ChannelSpec("imu.orient.roll", "rad", "roll angle from the IMU's attitude filter"),
    ChannelSpec("imu.orient.pitch", "rad", "pitch angle (positive nose down, ZYX)"),
    ChannelSpec("imu.orient.yaw", "rad", "yaw angle, counter-clockwise from east"),
    ChannelSpec("gnss.east", "m", "GNSS position east of the mission origin", True, NO_FIX),
    ChannelSpec("gnss.north", "m", "GNSS position north of the mission origin", True, NO_FIX),
    ChannelSpec("gnss.up", "m", "GNSS height above the mission origin", True, NO_FIX),
    ChannelSpec("gnss.speed", "m/s", "GNSS ground speed", True, NO_FIX),
    ChannelSpec("gnss.course", "rad", "GNSS course over ground, ccw from east", True, NO_FIX),
    ChannelSpec("gnss.fix", "1", "GNSS fix type: 0 none, 2 2-D, 3 3-D"),
    ChannelSpec("gnss.sats", "1", "number of satellites used in the solution"),
    ChannelSpec(
        "gnss.hdop", "1", "horizontal dilution of precision of the used satellites", True, NO_FIX
    ),
    ChannelSpec(
        "gnss.cn0", "dB-Hz", "mean carrier-to-noise density of sats in line of sight", True, NO_SKY
    ),
    ChannelSpec("cmd.v", "m/s", "commanded forward speed"),
    ChannelSpec("cmd.w", "rad/s", "commanded yaw rate"),
    ChannelSpec("odom.v", "m/s", "forward speed from wheel encoders"),
    ChannelSpec("odom.w", "rad/s", "yaw rate from wheel encoders"),
)

CHANNEL_NAMES: tuple[str, ...] = tuple(c.name for c in CHANNELS)
CHANNEL_INDEX: dict[str, int] = {c.name: i for i, c in enumerate(CHANNELS)}


def channel_index(name: str) -> int:
    """Column index of a channel, with a clear error for an unknown name.

    Examples
    --------
    >>> channel_index("wheel.fl.speed")
    0
    >>> len(CHANNELS) >= 40
    True
    """
    try:
        return CHANNEL_INDEX[name]
    except KeyError:
        raise ValueError(f"unknown channel {name!r}") from None
