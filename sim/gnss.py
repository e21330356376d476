"""GNSS receiver: local ENU fix with Gauss-Markov error, at its own rate and latency.

The receiver tracks a fixed constellation drawn per mission (each satellite with an
elevation-dependent carrier-to-noise density C/N0). A satellite is used while its
C/N0 stays above the tracking threshold; the number used sets the HDOP and the fix
type (3-D with 5 or more, 2-D with 3 or 4, none below 3). The position error is a
first-order Gauss-Markov process per axis (horizontal about 1.2 m, vertical about
2.5 m s.d. at the nominal HDOP), scaled by HDOP relative to nominal. A solution is
computed every ``1 / rate_hz`` seconds from the antenna state ``latency_s`` earlier
and held between updates. Without a fix, position, speed and course are NaN.
A jammer or obstruction (``gnss_cn0_suppression_db``) lowers every C/N0; a spoofer
(``gnss_offset_enu``) shifts the reported position.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from sim.effects import as_floats
from sim.noise import NormalRows

MAX_SATS = 24
NAN = float("nan")


@dataclass(frozen=True)
class GnssParams:
    """Receiver characteristics."""

    rate_hz: float = 5.0
    latency_s: float = 0.1
    horizontal_sd: float = 1.2  # m per axis, at the nominal HDOP
    vertical_sd: float = 2.5  # m
    error_tau: float = 60.0  # s, correlation time of the position error
    velocity_sd: float = 0.04  # m/s per axis (Doppler)
    track_threshold: float = 30.0  # dB-Hz, below it a satellite is lost
    cn0_floor: float = 15.0  # dB-Hz, the estimator's floor
    cn0_common_sd: float = 1.0  # dB, slow common variation (s.d.)
    cn0_common_tau: float = 20.0  # s
    cn0_sat_sd: float = 0.8  # dB, per-satellite, per-update noise
    hdop_nominal: float = 0.8
    min_speed_for_course: float = 0.3  # m/s

    def as_dict(self) -> dict[str, float]:
        """Plain dict for the recording's metadata."""
        return asdict(self)


def hdop_for(sats: int) -> float:
    """HDOP of a solution with ``sats`` satellites (99 without one).

    Examples
    --------
    >>> [round(hdop_for(n), 2) for n in (16, 8, 5, 3, 2)]
    [0.76, 1.14, 1.9, 7.5, 99.0]
    """
    return 0.5 + 3.5 / (sats - 2.5) if sats >= 3 else 99.0


def fix_for(sats: int) -> int:
    """Fix type for a number of used satellites: 3, 2 or 0.

    Examples
    --------
    >>> [fix_for(n) for n in (9, 5, 4, 3, 2)]
    [3, 3, 2, 2, 0]
    """
    return 3 if sats >= 5 else (2 if sats >= 3 else 0)


class Gnss:
    """The receiver; call :meth:`sample` once per 50 Hz sample, in order."""

    def __init__(
        self, rng: np.random.Generator, params: GnssParams | None = None, dt: float = 0.02
    ):
        self.p = p = params or GnssParams()
        self.dt = dt
        n_vis = int(rng.integers(14, 21))
        # Elevations with sin(el) uniform: C/N0 spread evenly from the horizon up, so
        # satellites drop out one by one as the suppression grows.
        elev = np.arcsin(rng.uniform(0.15, 1.0, n_vis))
        spread = rng.uniform(-2.0, 2.0, n_vis)
        self.sat_cn0 = (35.0 + 14.0 * np.sin(elev) + spread).tolist()
        self._noise = NormalRows(rng, 6 + MAX_SATS)
        self.every = max(1, round(1.0 / (p.rate_hz * dt)))
        self.lag = max(0, round(p.latency_s / dt))
        t_upd = self.every * dt
        self._a = math.exp(-t_upd / p.error_tau)
        self._b = math.sqrt(1.0 - self._a * self._a)
        self._ac = math.exp(-t_upd / p.cn0_common_tau)
        self._bc = math.sqrt(1.0 - self._ac * self._ac)
        # Start the error processes in their stationary distribution.
        e = rng.standard_normal(4)
        self.err = [p.horizontal_sd * e[0], p.horizontal_sd * e[1], p.vertical_sd * e[2]]
        self.common = p.cn0_common_sd * float(e[3])
        self._hist: list[tuple[float, ...]] = []
        self._k = 0
        self.out = [NAN] * 5 + [0.0, 0.0, 99.0, p.cn0_floor]
        self._course = NAN
        self._up = NAN

    def sample(
        self, pos: list[float], vel: list[float], suppression_db: float, offset
    ) -> list[float]:
        """Channel values ``[east, north, up, speed, course, fix, sats, hdop, cn0]``.

        ``pos`` and ``vel`` are the antenna's true world position and velocity now.
        """
        p = self.p
        n = self._noise.next()
        self._hist.append((pos[0], pos[1], pos[2], vel[0], vel[1]))
        if len(self._hist) > self.lag + 1:
            del self._hist[0]
        k = self._k
        self._k += 1
        if k % self.every:
            return self.out
        ex, ey, ez, ve, vn = self._hist[0]
        if self._course != self._course:  # first solution: course from the first state
            self._course = math.atan2(vn, ve) if math.hypot(ve, vn) > 1e-6 else 0.0

        a, b = self._a, self._b
        err = self.err
        err[0] = a * err[0] + b * p.horizontal_sd * n[0]
        err[1] = a * err[1] + b * p.horizontal_sd * n[1]
        err[2] = a * err[2] + b * p.vertical_sd * n[2]
        self.common = self._ac * self.common + self._bc * p.cn0_common_sd * n[5]

        base = self.common - float(suppression_db)
        used = 0
        total = 0.0
        sd = p.cn0_sat_sd
        thr = p.track_threshold
        for i, c in enumerate(self.sat_cn0):
            ci = c + base + sd * n[6 + i]
            if ci >= thr:
                used += 1
            total += ci if ci > p.cn0_floor else p.cn0_floor
        cn0 = total / len(self.sat_cn0)
        fix = fix_for(used)
        hdop = hdop_for(used)
        if fix == 0:
            self.out = [NAN, NAN, NAN, NAN, NAN, 0.0, float(used), hdop, cn0]
            return self.out
        ox, oy, oz = as_floats(offset)
        scale = hdop / p.hdop_nominal
        east = ex + scale * err[0] + ox
        north = ey + scale * err[1] + oy
        if fix == 3 or self._up != self._up:
            self._up = ez + scale * err[2] + oz
        up = self._up  # a 2-D fix holds the last height
        sve = ve + scale * p.velocity_sd * n[3]
        svn = vn + scale * p.velocity_sd * n[4]
        speed = math.hypot(sve, svn)
        if speed >= p.min_speed_for_course:
            self._course = math.atan2(svn, sve)
        self.out = [east, north, up, speed, self._course, float(fix), float(used), hdop, cn0]
        return self.out
