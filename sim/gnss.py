"""GNSS receiver: local ENU fix from a moving, partly occluded sky, at its own rate.

The sky. Each mission draws a multi-constellation sky of ``sky_sats`` satellites
spread evenly in sin(elevation) over the whole sphere (about half above the horizon),
each moving along its own great circle at ``sky_rate_deg_min`` (medium-orbit
satellites cross the sky at roughly half a degree a minute), so satellites rise
and set over a long mission and every geometry drifts. A satellite is in view above
``elevation_mask_deg`` unless something blocks the line of sight:

- buildings and trees around the mission area (``obstacles`` of them, drawn per
  mission outside the terrain square, so the robot never drives into one): each
  blocks the sky behind it up to the elevation of its top as seen from the robot, so
  what is blocked depends on where the robot is;
- the robot's own body (payload box, mast) behind the antenna, up to
  ``body_mask_deg`` in a sector of ``body_mask_width_deg`` opposite the heading, so
  what is blocked depends on where it points.

The receiver. A satellite in view is used while its C/N0 (elevation-dependent, with
a slow common variation and per-satellite noise) stays above the tracking threshold.
With 5 or more used the fix is 3-D, with 3 or 4 it is 2-D (height held), below 3 there
is none. HDOP comes from the used satellites' geometry, :func:`hdop_from_geometry`;
a solution whose geometry is singular or whose HDOP exceeds ``max_hdop`` is rejected
(no fix). The position error is a first-order Gauss-Markov process per axis
(horizontal about 1.2 m, vertical about 2.5 m s.d. at the nominal HDOP), scaled by
HDOP relative to nominal. A solution is computed every ``1 / rate_hz`` seconds from
the antenna state ``latency_s`` earlier and held between updates.

Undefined values are NaN, never a sentinel: without a fix, position, speed, course
and HDOP are NaN (``gnss.fix`` = 0 is the validity flag); ``gnss.cn0`` is NaN only
when no satellite at all is in line of sight. ``gnss.sats`` and ``gnss.fix`` are
always defined. A jammer or obstruction (``gnss_cn0_suppression_db``) lowers every
C/N0; a spoofer (``gnss_offset_enu``) shifts the reported position.

All randomness (sky, obstacles, noise) comes from the generator passed in, and the
numbers drawn never depend on the effects, so a fault-free twin matches to the byte.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from faultbed.sim.effects import as_floats

from faultbed.clock import SAMPLE_PERIOD_S

NAN = float("nan")


@dataclass(frozen=True)
class GnssParams:
    """Receiver and sky characteristics."""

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
    max_hdop: float = 20.0  # a solution with a worse geometry is rejected
    min_speed_for_course: float = 0.3  # m/s
    sky_sats: int = 38  # satellites on the whole sphere (about half above the horizon)
    sky_rate_deg_min: tuple[float, float] = (0.3, 0.6)  # angular speed along the track
    elevation_mask_deg: float = 5.0
    obstacles: int = 4  # buildings / trees around the mission area
    obstacle_height_m: tuple[float, float] = (5.0, 20.0)
    obstacle_radius_m: tuple[float, float] = (4.0, 12.0)
    body_mask_deg: float = 15.0  # the robot's body blocks the sky behind the antenna
    body_mask_width_deg: float = 80.0

    def as_dict(self) -> dict[str, float]:
        """Plain dict for the recording's metadata."""
        return asdict(self)


#: A pivot this small relative to the largest entry of ``G^T G`` means a singular
#: geometry (all satellites in one plane, say): rounding keeps it from exact zero.
_SINGULAR = 1e-10


def _inverse_diagonal(m: list[list[float]], i: int) -> float:
    """``(m^-1)[i, i]`` by Gaussian elimination with partial pivoting on ``m e_i``
    (NaN when a pivot is below :data:`_SINGULAR` of the scale: singular geometry)."""
    k = len(m)
    tiny = _SINGULAR * max(abs(v) for row in m for v in row)
    a = [[*row, 1.0 if r == i else 0.0] for r, row in enumerate(m)]
    for c in range(k):
        p = max(range(c, k), key=lambda r: abs(a[r][c]))
        if not abs(a[p][c]) > tiny:
            return NAN
        a[c], a[p] = a[p], a[c]
        for r in range(c + 1, k):
            f = a[r][c] / a[c][c]
            if f != 0.0:
                a[r] = [x - f * y for x, y in zip(a[r], a[c], strict=True)]
    x = [0.0] * k
    for r in range(k - 1, -1, -1):
        x[r] = (a[r][k] - sum(a[r][j] * x[j] for j in range(r + 1, k))) / a[r][r]
    return x[i]


def hdop_from_geometry(los: np.ndarray, solve_height: bool = True) -> float:
    """HDOP of a solution from the unit line-of-sight vectors of its satellites.

    The standard dilution-of-precision formula: with the geometry matrix
    ``G = [e_i | 1]`` (one row per satellite, ``e_i`` its unit vector in local
    east-north-up, the 1 for the receiver clock), ``Q = (G^T G)^-1`` and
    ``HDOP = sqrt(Q_ee + Q_nn)``. A 2-D solution (``solve_height=False``) holds the
    height, so its ``G`` has no up column. NaN where the geometry is singular (too
    few satellites, or all on one line).

    It is written here because no maintained Python package offers DOP on plain
    arrays: gnss-lib-py computes it, but on its own ``NavData`` tables (pandas, one
    epoch at a time), far too heavy for a 5 Hz simulator loop and a dependency of its
    own. It is written in scalar float arithmetic, not on numpy's linear algebra:
    BLAS and LAPACK sum in an order that depends on the kernel OpenBLAS picks for the
    CPU, and this value scales the GNSS noise, so a recording would differ in its
    last bits from one machine to the next. Here the same seed gives the same bytes
    on any IEEE-754 machine (the matrix is at most 4 x 4: a few microseconds).

    Examples
    --------
    >>> import numpy as np
    >>> el = np.radians([90.0, 30.0, 30.0, 30.0])
    >>> az = np.radians([0.0, 0.0, 120.0, 240.0])
    >>> los = np.c_[np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)]
    >>> round(hdop_from_geometry(los), 3)  # one overhead, three evenly round at 30 deg
    1.333
    >>> hdop_from_geometry(los[:2])  # two satellites: no solution
    nan
    """
    los = np.asarray(los, dtype=np.float64)
    cols = 3 if solve_height else 2
    if los.ndim != 2 or los.shape[0] < cols + 1:
        return NAN
    rows = [[float(v) for v in r[:cols]] + [1.0] for r in los]
    k = cols + 1
    m = [[sum(r[i] * r[j] for r in rows) for j in range(k)] for i in range(k)]
    h = _inverse_diagonal(m, 0) + _inverse_diagonal(m, 1)
    # A near-singular geometry inverts to huge (callers cap HDOP) or negative values.
    if not (h > 0.0 and math.isfinite(h)):
        return NAN
    return math.sqrt(h)


def fix_for(sats: int) -> int:
    """Fix type for a number of used satellites: 3, 2 or 0.

    Examples
    --------
    >>> [fix_for(n) for n in (9, 5, 4, 3, 2)]
    [3, 3, 2, 2, 0]
    """
    return 3 if sats >= 5 else (2 if sats >= 3 else 0)


class Sky:
    """The mission's satellites and the obstacles that can hide them.

    Parameters
    ----------
    rng : numpy.random.Generator
        Draws the tracks and the obstacles (a fixed number of draws each).
    params : GnssParams
        Sky size, track speeds, masks, obstacles.
    area_half_m : float
        Half the side of the terrain square; obstacles stand outside it.

    Examples
    --------
    >>> import numpy as np
    >>> sky = Sky(np.random.default_rng(0), GnssParams(), 60.0)
    >>> u0, u1 = sky.directions(0.0), sky.directions(3600.0)
    >>> bool(np.allclose(np.linalg.norm(u1, axis=1), 1.0)), bool(np.abs(u1 - u0).max() > 0.1)
    (True, True)
    """

    def __init__(self, rng: np.random.Generator, params: GnssParams, area_half_m: float):
        p = params
        n = int(p.sky_sats)
        if not 4 <= n <= 200:
            raise ValueError(f"gnss.sky_sats: expected 4..200, got {n}")
        track_rng, obstacle_rng = rng.spawn(2)
        draws = track_rng.uniform(size=(n, 5))
        # Stratified in sin(elevation): an even spread from horizon to zenith every
        # mission (so high satellites always exist), random azimuths and tracks.
        z = -1.0 + 2.0 * (np.arange(n) + draws[:, 0]) / n
        az = 2.0 * math.pi * draws[:, 1]
        r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
        a = np.c_[r * np.sin(az), r * np.cos(az), z]
        # Direction of motion: a random unit vector perpendicular to a.
        east = np.c_[np.cos(az), -np.sin(az), np.zeros(n)]  # horizontal, along az + 90
        up = np.cross(a, east)
        phi = 2.0 * math.pi * draws[:, 2]
        self.a = a
        self.b = np.cos(phi)[:, None] * east + np.sin(phi)[:, None] * up
        lo, hi = p.sky_rate_deg_min
        self.rate = np.radians(lo + (hi - lo) * draws[:, 3]) / 60.0  # rad/s
        self.spread = -2.0 + 4.0 * draws[:, 4]  # dB, per-satellite antenna/cable loss
        self.sin_mask = math.sin(math.radians(p.elevation_mask_deg))

        # Obstacles: outside the terrain square, on a random side, so that the robot
        # (which stays inside) is never in one; columns x, y, radius, height.
        m = int(p.obstacles)
        if not 0 <= m <= 64:
            raise ValueError(f"gnss.obstacles: expected 0..64, got {m}")
        od = obstacle_rng.uniform(size=(m, 5))
        rlo, rhi = p.obstacle_radius_m
        hlo, hhi = p.obstacle_height_m
        radius = rlo + (rhi - rlo) * od[:, 2]
        along = (2.0 * od[:, 0] - 1.0) * (area_half_m + 20.0)
        out = area_half_m + radius + 5.0 + 30.0 * od[:, 1]
        side = np.floor(4.0 * od[:, 3]).astype(int)
        ox = np.choose(side, [out, -out, along, along])
        oy = np.choose(side, [along, along, out, -out])
        self.obstacles = np.c_[ox, oy, radius, hlo + (hhi - hlo) * od[:, 4]]
        self._cos_body = math.cos(math.radians(0.5 * p.body_mask_width_deg))
        self._tan_body = math.tan(math.radians(p.body_mask_deg))

    @property
    def n(self) -> int:
        """Number of satellites on the sphere."""
        return int(self.a.shape[0])

    def directions(self, t: float) -> np.ndarray:
        """(n, 3) unit vectors (east, north, up) from the receiver to each satellite."""
        th = self.rate * t
        return self.a * np.cos(th)[:, None] + self.b * np.sin(th)[:, None]

    def line_of_sight(self, u: np.ndarray, x: float, y: float, yaw: float) -> np.ndarray:
        """Bool (n,): above the elevation mask and hidden by no obstacle nor the body.

        ``u`` from :meth:`directions`; (x, y) the antenna's position, ``yaw`` the
        heading (rad, ccw from east).
        """
        ue, un, uu = u[:, 0], u[:, 1], u[:, 2]
        ok = uu >= self.sin_mask
        hxy = np.sqrt(ue * ue + un * un) + 1e-12
        tan_el = uu / hxy
        for ox, oy, rad, h in self.obstacles.tolist():
            dx, dy = ox - x, oy - y
            d = math.hypot(dx, dy)
            clear = max(d - rad, 3.0)
            # Inside the angular half-width asin(rad / d) and below the top.
            cos_half = math.sqrt(max(0.0, 1.0 - (rad / d) ** 2)) if d > rad else -1.0
            cos_d = (ue * dx + un * dy) / (hxy * d)
            ok &= ~((cos_d > cos_half) & (tan_el < h / clear))
        if self._tan_body > 0.0:
            # The body is behind the antenna: direction -heading.
            cos_b = -(ue * math.cos(yaw) + un * math.sin(yaw)) / hxy
            ok &= ~((cos_b > self._cos_body) & (tan_el < self._tan_body))
        return ok


class Gnss:
    """The receiver; call :meth:`sample` once per 50 Hz sample, in order.

    Parameters
    ----------
    rng : numpy.random.Generator
        The GNSS stream: the sky, the obstacles and every noise draw.
    params : GnssParams, optional
    dt : float
        The sample period (s).
    area_half_m : float
        Half the side of the terrain square (obstacles stand outside it).
    """

    def __init__(
        self,
        rng: np.random.Generator,
        params: GnssParams | None = None,
        dt: float = SAMPLE_PERIOD_S,
        area_half_m: float = 60.0,
    ):
        self.p = p = params or GnssParams()
        self.dt = dt
        sky_rng, self._rng = rng.spawn(2)
        self.sky = Sky(sky_rng, p, area_half_m)
        self.every = max(1, round(1.0 / (p.rate_hz * dt)))
        self.lag = max(0, round(p.latency_s / dt))
        t_upd = self.every * dt
        self._a = math.exp(-t_upd / p.error_tau)
        self._b = math.sqrt(1.0 - self._a * self._a)
        self._ac = math.exp(-t_upd / p.cn0_common_tau)
        self._bc = math.sqrt(1.0 - self._ac * self._ac)
        # Start the error processes in their stationary distribution.
        e = self._rng.standard_normal(4)
        self.err = [p.horizontal_sd * e[0], p.horizontal_sd * e[1], p.vertical_sd * e[2]]
        self.common = p.cn0_common_sd * float(e[3])
        self._hist: list[tuple[float, ...]] = []
        self._k = 0
        self.out = [NAN] * 5 + [0.0, 0.0, NAN, NAN]
        self._course = NAN
        self._up = NAN

    def sample(
        self,
        pos: list[float],
        vel: list[float],
        suppression_db: float,
        offset,
        quat: list[float] | None = None,
    ) -> list[float]:
        """Channel values ``[east, north, up, speed, course, fix, sats, hdop, cn0]``.

        ``pos`` and ``vel`` are the antenna's true world position and velocity now,
        ``quat`` the body's orientation (w, x, y, z; the body mask follows its yaw).
        """
        p = self.p
        if quat is None:
            yaw = 0.0
        else:
            w, x, y, z = quat
            yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        self._hist.append((pos[0], pos[1], pos[2], vel[0], vel[1], yaw))
        if len(self._hist) > self.lag + 1:
            del self._hist[0]
        k = self._k
        self._k += 1
        if k % self.every:
            return self.out
        ex, ey, ez, ve, vn, yaw = self._hist[0]
        sky = self.sky
        # One draw per update, the same count whatever happens: the twin's numbers.
        n = self._rng.standard_normal(6 + sky.n)
        if self._course != self._course:  # first solution: course from the first state
            self._course = math.atan2(vn, ve) if math.hypot(ve, vn) > 1e-6 else 0.0

        a, b = self._a, self._b
        err = self.err
        err[0] = a * err[0] + b * p.horizontal_sd * float(n[0])
        err[1] = a * err[1] + b * p.horizontal_sd * float(n[1])
        err[2] = a * err[2] + b * p.vertical_sd * float(n[2])
        self.common = self._ac * self.common + self._bc * p.cn0_common_sd * float(n[5])

        u = sky.directions(k * self.dt)
        los = sky.line_of_sight(u, ex, ey, yaw)
        cn0_sat = 35.0 + 14.0 * u[:, 2] + sky.spread
        cn0_sat += (self.common - float(suppression_db)) + p.cn0_sat_sd * n[6:]
        used = los & (cn0_sat >= p.track_threshold)
        n_los = int(np.count_nonzero(los))
        n_used = int(np.count_nonzero(used))
        cn0 = float(np.maximum(cn0_sat[los], p.cn0_floor).mean()) if n_los else NAN
        fix = fix_for(n_used)
        hdop = hdop_from_geometry(u[used], solve_height=fix == 3) if fix else NAN
        if not hdop <= p.max_hdop:  # NaN (singular) or too poor a geometry
            fix, hdop = 0, NAN
        if fix == 0:
            self.out = [NAN, NAN, NAN, NAN, NAN, 0.0, float(n_used), NAN, cn0]
            return self.out
        ox, oy, oz = as_floats(offset)
        scale = hdop / p.hdop_nominal
        east = ex + scale * err[0] + ox
        north = ey + scale * err[1] + oy
        if fix == 3 or self._up != self._up:
            self._up = ez + scale * err[2] + oz
        up = self._up  # a 2-D fix holds the last height
        sve = ve + scale * p.velocity_sd * float(n[3])
        svn = vn + scale * p.velocity_sd * float(n[4])
        speed = math.hypot(sve, svn)
        if speed >= p.min_speed_for_course:
            self._course = math.atan2(svn, sve)
        self.out = [east, north, up, speed, self._course, float(fix), float(n_used), hdop, cn0]
        return self.out
