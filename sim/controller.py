"""Control: a waypoint follower (v, w commands) and the wheel-speed motor driver.

The follower steers toward the current waypoint with a heading-proportional yaw rate,
slows for sharp turns and at the end of the route, and limits acceleration. A
pedestrian layer may scale its speed or add a yaw-rate offset (stop or swerve).
The driver turns (v, w) into four wheel-speed targets by skid-steer kinematics and
closes a PI loop per wheel on the encoder speed, with a back-EMF feed-forward, a
supply-voltage limit and a current limit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from faultbed.clock import SAMPLE_PERIOD_S


def wrap_angle(a: float) -> float:
    """Angle wrapped to [-pi, pi).

    Examples
    --------
    >>> round(wrap_angle(3 * math.pi / 2), 4)
    -1.5708
    """
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class WaypointFollower:
    """Follow a list of (east, north) waypoints; counts the waypoints reached.

    Examples
    --------
    >>> f = WaypointFollower([[5.0, 0.0]], cruise_speed=1.0)
    >>> v, w = f.command(0.0, 0.0, 0.0)
    >>> v > 0 and w == 0.0
    True
    >>> f.command(4.5, 0.0, 0.0) and f.reached
    1
    """

    def __init__(
        self,
        waypoints: Sequence[Sequence[float]],
        cruise_speed: float = 1.2,
        max_yaw_rate: float = 1.0,
        tolerance: float = 1.0,
        accel: float = 0.6,
        decel: float = 1.2,
        yaw_accel: float = 2.5,
        heading_gain: float = 1.8,
        dt: float = SAMPLE_PERIOD_S,
    ):
        self.waypoints = [(float(p[0]), float(p[1])) for p in waypoints]
        self.cruise = cruise_speed
        self.max_w = max_yaw_rate
        self.tol = tolerance
        self.accel, self.decel, self.yaw_accel = accel, decel, yaw_accel
        self.kh = heading_gain
        self.dt = dt
        self.index = 0
        self.reached = 0
        self.v = 0.0
        self.w = 0.0

    @property
    def done(self) -> bool:
        """True once every waypoint has been reached."""
        return self.index >= len(self.waypoints)

    def command(
        self, x: float, y: float, yaw: float, speed_factor: float = 1.0, yaw_offset: float = 0.0
    ) -> tuple[float, float]:
        """Forward speed (m/s) and yaw rate (rad/s) for the pose (x, y, yaw)."""
        v_des = w_des = 0.0
        while self.index < len(self.waypoints):
            tx, ty = self.waypoints[self.index]
            dist = math.hypot(tx - x, ty - y)
            if dist > self.tol:
                err = wrap_angle(math.atan2(ty - y, tx - x) - yaw)
                w_des = max(-self.max_w, min(self.max_w, self.kh * err))
                c = math.cos(err)
                v_des = self.cruise * c * c if abs(err) < math.radians(60.0) else 0.0
                if self.index == len(self.waypoints) - 1:
                    v_des = min(v_des, math.sqrt(2.0 * 0.5 * self.decel * dist))
                break
            self.index += 1
            self.reached += 1
        v_des *= speed_factor
        w_des = max(-self.max_w, min(self.max_w, w_des + yaw_offset))
        dv = v_des - self.v
        lim = (
            self.accel if dv * self.v >= 0.0 and abs(v_des) > abs(self.v) else self.decel
        ) * self.dt
        self.v += max(-lim, min(lim, dv))
        lim_w = self.yaw_accel * self.dt
        self.w += max(-lim_w, min(lim_w, w_des - self.w))
        return self.v, self.w


class WheelDriver:
    """Four PI wheel-speed loops producing motor terminal voltages.

    One loop per hub motor, as with four independent motor controllers: a fault on
    one wheel shows first in that wheel's current and voltage. On a rigid skid-steer
    chassis the loops also push against each other a little through the ground
    (after turns, currents of a side's two wheels can differ for a few seconds).

    Parameters
    ----------
    radius : float
        Nominal wheel radius (m), for the kinematics.
    track_eff : float
        Effective track width of skid steering (m): the geometric track times a
        slip factor, so that commanded and achieved yaw rates roughly agree.
    k_nominal, r_nominal : float
        The motor's nominal torque constant and resistance, for feed-forward and the
        current limit.
    """

    def __init__(
        self,
        radius: float,
        track_eff: float,
        k_nominal: float,
        r_nominal: float,
        current_limit: float,
        kp: float = 1.5,
        ki: float = 12.0,
        dt: float = SAMPLE_PERIOD_S,
    ):
        self.r = radius
        self.b = track_eff
        self.k = k_nominal
        self.res = r_nominal
        self.ilim = current_limit
        self.kp, self.ki, self.dt = kp, ki, dt
        self.integ = [0.0, 0.0, 0.0, 0.0]

    def targets(self, v: float, w: float) -> tuple[float, float]:
        """Left and right wheel-speed targets (rad/s)."""
        half = 0.5 * w * self.b
        return (v - half) / self.r, (v + half) / self.r

    def voltages(
        self,
        v: float,
        w: float,
        measured: Sequence[float],
        true_speed: Sequence[float],
        v_supply: float,
    ) -> list[float]:
        """Terminal voltages (fl, fr, rl, rr) for command (v, w).

        ``measured`` are the encoder speeds the loop sees; ``true_speed`` the actual
        speeds, which the current limit (a current sensor in the driver) acts on.
        """
        left, right = self.targets(v, w)
        vmax = 0.95 * v_supply
        out = [0.0, 0.0, 0.0, 0.0]
        k, ki, kp, dt = self.k, self.ki, self.kp, self.dt
        climit = self.ilim * self.res
        for i in range(4):
            target = left if i % 2 == 0 else right
            err = target - measured[i]
            integ = self.integ[i] + ki * err * dt
            u = k * target + kp * err + integ
            lo = max(-vmax, k * true_speed[i] - climit)
            hi = min(vmax, k * true_speed[i] + climit)
            if u > hi:
                u = hi
                integ = min(integ, self.integ[i])  # anti-windup: no growth when saturated
            elif u < lo:
                u = lo
                integ = max(integ, self.integ[i])
            self.integ[i] = integ
            out[i] = u
        return out
