"""The physics-residual Teacher: the robot's own physical relations, fitted on nominal data.

Each residual is a relation a robotics engineer writes for this robot, ``y ~ A b``,
with regressors ``A`` built causally from the channels (a step's row uses samples up
to that step only) and coefficients ``b`` identified by ordinary least squares
(:func:`numpy.linalg.lstsq`) on nominal recordings. No coefficient is taken from the
simulator: torque constants, resistances, efficiencies, the OCV curve and the
kinematics all come out of the fit (copper's temperature coefficient, a material
constant, is the one number given). Per wheel ``w`` (fl, fr, rl, rr; left side fl,
rl), with ``u`` the driver voltage, ``i`` the current, ``omega`` the encoder speed:

``power_balance``
    battery power ``V I`` against the wheels' electrical power (the positive and the
    regenerating parts separately: driver losses differ) and a constant electronics
    load. A parasitic drain shows here as a hundred watts.
``battery_voltage``
    an equivalent circuit: ``V = OCV(soc) - R0 I - V_rc``; OCV as a piecewise-linear
    curve of ``battery.soc`` (hat functions on knots at the training charges'
    quantiles, at least :data:`SOC_KNOT_SPACING` apart), ``V_rc`` from the current
    low-passed at 10, 60 and 300 s. Beyond the training charges by more than
    :data:`SOC_MARGIN` the residual is missing: the OCV there would be an
    extrapolation, and the residual stands aside rather than alarm at every step.
``wheel.<w>.electrical``
    the motor law ``i = (u - K omega) / R(T)``, with ``R(T) = R_20 (1 + alpha (T -
    20))`` and alpha copper's temperature coefficient (:data:`COPPER_ALPHA`, a
    material constant, the one number not fitted): ``i (1 + alpha (T - 20))`` against
    ``u, omega, 1``.
``wheel.<w>.load``
    the current the wheel's motion asks for: rolling resistance (``tanh(omega / 0.5)``),
    viscous drag (``omega``), inertia (the wheel's acceleration), the body's
    longitudinal specific force (acceleration and slope, ``imu.accel.x``) and the
    skid-steer turning load (yaw rate, signed by side and unsigned, and its product
    with the rolling direction).
``wheel.<w>.drag``
    the rolling and viscous part of that wheel's load re-estimated over a causal
    window (a parameter-estimate residual, :class:`ResidualSpec` ``ratio``): the
    wheel's extra drag, whatever the turns do to its current.
``side.<left,right>.load``
    the load relation for the summed current of a side (after turns the front and
    rear wheels of a side push against each other; their sum does not see it).
``drive.load``
    the same for the sum of the four currents (the common mode: a heavier robot).
``drive.mass``
    the mass-proportional part of ``drive.load`` (rolling, inertia, specific force)
    re-estimated over a causal window: the robot's load ratio (overload).
``odometry.yaw_gyro``
    the gyro's yaw rate against the encoders' ``right - left`` speed difference.
``wheels.left_pair`` / ``wheels.right_pair``
    front minus rear encoder speed on each side (a rigid chassis turns both alike).
``gnss.speed_odometry``
    GNSS ground speed against the encoders' mean speed 0.1 s and 0.2 s earlier (the
    receiver's latency and update interval); only at steps with a GNSS speed.
``gnss.cn0``, ``gnss.sats``
    carrier-to-noise density and satellites used, against their nominal level;
    only low values count.
``gnss.no_fix``
    1 where the receiver reports no position (``gnss.east`` NaN), else 0; only high
    values count.

Standardisation and score: each residual is smoothed by a causal exponential moving
average (``smooth`` steps; steps where the residual is missing are skipped), then
standardised robustly, ``z = (r - median) / scale``, with the median of the smoothed
residual on held-out nominal calibration data (the last ``holdout`` of each training
series; the least squares use the rest) and ``scale`` the larger of 1.4826 MAD and
the ``tail`` quantile of ``|r - median|`` over the normal's (heavy tails). The moving
average starts at the residual's nominal median, so a start-up transient of the
first sample is not an alarm. A step's score combines the residuals' ``|z|``
(one-sided ones clipped at 0): ``max`` (default), ``rms`` or ``sumsq``. A residual
missing at a step contributes 0. ``docs/teachers.md`` has the measured detection per
fault kind.

NaN: GNSS channels may be NaN (no fix); a GNSS residual is missing there. Any other
channel's NaN is held at its last valid value (0 before the first), as elsewhere.

Examples
--------
>>> len(RESIDUALS), RESIDUALS[:2]
(25, ('power_balance', 'battery_voltage'))
>>> ResidualTeacher(("gnss.sats",), residuals=["gnss.cn0"])  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
ValueError: residual Teacher: needs channel 'gnss.cn0' (residual 'gnss.cn0'), which ...
"""

from __future__ import annotations

import time
import zipfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from faultbed.models.preprocess import forward_fill
from faultbed.models.teacher.artifact import (
    check_channels,
    check_series,
    read_manifest,
    write_manifest,
)

from faultbed.clock import SAMPLE_PERIOD_S

ARRAYS = "residual.npz"
WHEELS = ("fl", "fr", "rl", "rr")
SIDE = {"fl": -1.0, "fr": 1.0, "rl": -1.0, "rr": 1.0}
#: How :meth:`ResidualTeacher.channel_attribution` blames a residual on channels.
BLAMES = ("measured", "needs", "both")
COMBINES = ("max", "rms", "sumsq")
GNSS_NAN_OK = frozenset({"gnss.east", "gnss.north", "gnss.up", "gnss.speed", "gnss.course"})


# ---------------------------------------------------------------------- signals
def ema(x: np.ndarray, n: float, start: float | None = None) -> np.ndarray:
    """Causal exponential moving average with time constant ``n`` steps (x finite).

    ``y[t] = y[t-1] + (x[t] - y[t-1]) / n`` with ``y[-1] = start`` (``x[0]`` when
    None: the filter starts settled on the first value).

    Examples
    --------
    >>> ema(np.array([0.0, 1.0, 1.0]), 2.0).tolist()
    [0.0, 0.5, 0.75]
    >>> ema(np.array([4.0, 4.0]), 2.0, start=0.0).tolist()
    [2.0, 3.0]
    """
    from scipy.signal import lfilter

    x = np.asarray(x, dtype=np.float64)
    if x.size == 0 or n <= 1.0:
        return x.copy()
    a = 1.0 / float(n)
    y0 = x[0] if start is None else float(start)
    y, _ = lfilter([a], [1.0, a - 1.0], x, zi=[(1.0 - a) * y0])
    return y


def _lag(x: np.ndarray, k: int) -> np.ndarray:
    """``x`` delayed by ``k`` steps (the first value repeated before the start)."""
    if k <= 0:
        return x
    return np.concatenate([np.full(min(k, x.size), x[0] if x.size else 0.0), x[:-k]])


def _backdiff(x: np.ndarray) -> np.ndarray:
    """Backward difference per second (0 at the first step)."""
    return np.concatenate([[0.0], np.diff(x)]) / SAMPLE_PERIOD_S if x.size else x


class _Signals:
    """Channel columns by name plus derived causal signals, computed once per series."""

    def __init__(self, x: np.ndarray, index: dict[str, int], soc_knots: np.ndarray | None):
        self.x = x
        self.index = index
        self.soc_knots = soc_knots
        self._cache: dict[str, np.ndarray] = {}

    def ch(self, name: str) -> np.ndarray:
        if name not in self._cache:
            col = self.x[:, self.index[name]]
            if name in GNSS_NAN_OK:
                self._cache[name] = col  # NaN means "no value", kept
            else:
                self._cache[name] = forward_fill(col[:, None])[:, 0]
        return self._cache[name]

    def get(self, key: str, make: Callable[[], np.ndarray]) -> np.ndarray:
        if key not in self._cache:
            self._cache[key] = make()
        return self._cache[key]

    def omega(self, w: str) -> np.ndarray:
        return self.ch(f"wheel.{w}.speed")

    def alpha(self, w: str) -> np.ndarray:
        # Encoder speeds are quantised: smooth over 0.1 s before differencing.
        return self.get(f"alpha.{w}", lambda: _backdiff(ema(self.omega(w), 5.0)))

    def mean_omega(self) -> np.ndarray:
        return self.get("omega.mean", lambda: np.mean([self.omega(w) for w in WHEELS], axis=0))

    def yaw_rate(self) -> np.ndarray:
        return self.ch("imu.gyro.z")


# ---------------------------------------------------------------------- residuals
@dataclass(frozen=True)
class ResidualSpec:
    """One physical relation ``y ~ A b``.

    Attributes
    ----------
    name : str
        Residual name (stable; stored in the manifest).
    needs : tuple of str
        Channels it reads.
    regressors : tuple of str
        Names of ``A``'s columns, in order (documentation and manifest).
    side : int
        0: both signs count; +1: only high values; -1: only low values.
    floor : float
        Smallest standardisation scale (physical units): a residual that never moves
        on nominal data (an indicator) must not turn float noise into alarms.
    build : callable
        Signals -> (y, A), one row per step.
    ratio : tuple of int
        Empty for a plain residual ``y - A b``. Otherwise the residual is a parameter
        estimate: the regression of ``r = y - A b`` on ``phi``, the fitted
        contribution of these columns of ``A`` (``phi = A[:, ratio] b[ratio]``), over
        a causal window: ``EMA(r phi) / (EMA(phi^2) + eps)``. It reads as "the load
        this part of the model predicts is off by this fraction" (a heavier robot, a
        dragging bearing) and averages away what does not scale with ``phi``.
    measured : tuple of str
        The channels ``y`` is computed from, the quantity the relation predicts; empty
        when it is every channel of ``needs``. :meth:`ResidualTeacher.channel_attribution`
        may blame a residual on these alone.
    """

    name: str
    needs: tuple[str, ...]
    regressors: tuple[str, ...]
    side: int
    floor: float
    build: Callable[[_Signals], tuple[np.ndarray, np.ndarray]]
    ratio: tuple[int, ...] = ()
    measured: tuple[str, ...] = ()


def _wheel_channels(*kinds: str) -> tuple[str, ...]:
    return tuple(f"wheel.{w}.{k}" for w in WHEELS for k in kinds)


def _power_balance(s: _Signals) -> tuple[np.ndarray, np.ndarray]:
    p = np.stack([s.ch(f"wheel.{w}.voltage") * s.ch(f"wheel.{w}.current") for w in WHEELS])
    a = np.stack([np.clip(p, 0, None).sum(0), np.clip(p, None, 0).sum(0), np.ones(p.shape[1])], 1)
    return s.ch("battery.voltage") * s.ch("battery.current"), a


def _soc_basis(soc: np.ndarray, knots: np.ndarray) -> np.ndarray:
    """Piecewise-linear hat functions on increasing ``knots`` (they sum to 1); outside
    the knots the end segments extend linearly (a mission may start at a state of
    charge the training missions never had)."""
    j = np.clip(np.searchsorted(knots, soc, side="right") - 1, 0, knots.size - 2)
    frac = (soc - knots[j]) / (knots[j + 1] - knots[j])
    out = np.zeros((soc.size, knots.size))
    rows = np.arange(soc.size)
    out[rows, j] = 1.0 - frac
    out[rows, j + 1] = frac
    return out


#: How far (state of charge) beyond the training missions' charges the OCV curve is
#: still trusted. Further out the curve is an extrapolation, and its error (tens of
#: mV a cell at 0.1 beyond a narrow band) would read as tens of standard deviations
#: of a residual fitted to within the sensor's noise: the residual stands aside there
#: (missing: it adds nothing to the score) instead of alarming at every step.
SOC_MARGIN = 0.01
#: Fewest state of charge between two OCV knots: knots at quantiles of a few
#: missions' charges otherwise crowd inside one mission's small range, where their
#: segments' slopes are fitted to noise.
SOC_KNOT_SPACING = 0.02


def soc_knots(soc: np.ndarray, n: int) -> np.ndarray:
    """Up to ``n`` OCV knots at quantiles of the training charges ``soc``, at least
    :data:`SOC_KNOT_SPACING` apart, the first and last at the charges' extremes.

    Examples
    --------
    >>> soc = np.r_[np.linspace(0.648, 0.652, 50), np.linspace(0.778, 0.782, 50)]
    >>> soc_knots(soc, 6).round(3).tolist()  # two clusters: no knot inside one
    [0.648, 0.782]
    """
    q = np.quantile(soc, np.linspace(0.001, 0.999, n))
    lo, hi = float(q[0]), float(q[-1])
    if hi - lo < SOC_KNOT_SPACING:
        return np.array([lo, max(hi, lo + 1e-3)])
    kept = [lo]
    for k in q[1:-1]:
        if k - kept[-1] >= SOC_KNOT_SPACING and hi - k >= SOC_KNOT_SPACING:
            kept.append(float(k))
    return np.array([*kept, hi])


def _battery_voltage(s: _Signals) -> tuple[np.ndarray, np.ndarray]:
    if s.soc_knots is None:
        raise ValueError("residual: battery_voltage needs the state-of-charge knots")
    i = s.ch("battery.current")
    soc = s.ch("battery.soc")
    cols = [_soc_basis(soc, s.soc_knots)]
    cols += [np.stack([i, ema(i, 500.0), ema(i, 3000.0), ema(i, 15000.0)], axis=1)]
    inside = (soc >= s.soc_knots[0] - SOC_MARGIN) & (soc <= s.soc_knots[-1] + SOC_MARGIN)
    return np.where(inside, s.ch("battery.voltage"), np.nan), np.concatenate(cols, axis=1)


#: Resistance temperature coefficient of copper (1/K), a material constant: the
#: winding resistance is ``R(T) = R_20 (1 + alpha (T - 20))``. Fitted instead (as the
#: terms ``u T`` and ``omega T`` were), it is unidentifiable from missions at one
#: ambient temperature, and the motor law then fails at any other.
COPPER_ALPHA = 0.00393


def _electrical(w: str) -> Callable[[_Signals], tuple[np.ndarray, np.ndarray]]:
    def build(s: _Signals) -> tuple[np.ndarray, np.ndarray]:
        u, om, temp = s.ch(f"wheel.{w}.voltage"), s.omega(w), s.ch(f"wheel.{w}.temp")
        # i R(T) / R_20 = (u - K omega) / R_20: the current the winding would carry at 20 C
        i20 = s.ch(f"wheel.{w}.current") * (1.0 + COPPER_ALPHA * (temp - 20.0))
        return i20, np.stack([u, om, np.ones_like(u)], axis=1)

    return build


def _load_columns(s: _Signals, om: np.ndarray, al: np.ndarray, side: float) -> np.ndarray:
    gz = s.yaw_rate()
    roll = np.tanh(om / 0.5)
    return np.stack(
        [
            np.ones_like(om),
            roll,
            om,
            al,
            s.ch("imu.accel.x"),
            side * gz,
            np.abs(gz),
            roll * np.abs(gz),
            side * _backdiff(ema(gz, 5.0)),
        ],
        axis=1,
    )


_LOAD_REGRESSORS = (
    "1",
    "tanh(omega/0.5)",
    "omega",
    "d omega/dt",
    "imu.accel.x",
    "side*gyro.z",
    "|gyro.z|",
    "tanh(omega/0.5)*|gyro.z|",
    "side*d gyro.z/dt",
)


def _load(w: str) -> Callable[[_Signals], tuple[np.ndarray, np.ndarray]]:
    def build(s: _Signals) -> tuple[np.ndarray, np.ndarray]:
        a = _load_columns(s, s.omega(w), s.alpha(w), SIDE[w])
        return s.ch(f"wheel.{w}.current"), a

    return build


def _drive_load(s: _Signals) -> tuple[np.ndarray, np.ndarray]:
    om = s.mean_omega()
    al = np.mean([s.alpha(w) for w in WHEELS], axis=0)
    a = _load_columns(s, om, al, 0.0)[:, [0, 1, 2, 3, 4, 6, 7]]
    return np.sum([s.ch(f"wheel.{w}.current") for w in WHEELS], axis=0), a


def _side_load(front: str, rear: str) -> Callable[[_Signals], tuple[np.ndarray, np.ndarray]]:
    def build(s: _Signals) -> tuple[np.ndarray, np.ndarray]:
        om = 0.5 * (s.omega(front) + s.omega(rear))
        al = 0.5 * (s.alpha(front) + s.alpha(rear))
        a = _load_columns(s, om, al, SIDE[front])
        return s.ch(f"wheel.{front}.current") + s.ch(f"wheel.{rear}.current"), a

    return build


def _yaw(s: _Signals) -> tuple[np.ndarray, np.ndarray]:
    left = 0.5 * (s.omega("fl") + s.omega("rl"))
    right = 0.5 * (s.omega("fr") + s.omega("rr"))
    return s.yaw_rate(), np.stack([right - left, np.ones_like(left)], axis=1)


def _pair(front: str, rear: str) -> Callable[[_Signals], tuple[np.ndarray, np.ndarray]]:
    def build(s: _Signals) -> tuple[np.ndarray, np.ndarray]:
        d = s.omega(front) - s.omega(rear)
        return d, np.ones((d.size, 1))

    return build


def _gnss_speed(s: _Signals) -> tuple[np.ndarray, np.ndarray]:
    om = np.abs(s.mean_omega())
    a = np.stack([_lag(om, 5), _lag(om, 10), np.ones_like(om)], axis=1)
    return s.ch("gnss.speed"), a


def _level(name: str) -> Callable[[_Signals], tuple[np.ndarray, np.ndarray]]:
    def build(s: _Signals) -> tuple[np.ndarray, np.ndarray]:
        y = s.ch(name)
        return y, np.ones((y.size, 1))

    return build


def _no_fix(s: _Signals) -> tuple[np.ndarray, np.ndarray]:
    y = (~np.isfinite(s.ch("gnss.east"))).astype(np.float64)
    return y, np.ones((y.size, 1))


def _specs() -> tuple[ResidualSpec, ...]:
    wheel_power = _wheel_channels("voltage", "current")
    out = [
        ResidualSpec(
            "power_balance",
            (*wheel_power, "battery.voltage", "battery.current"),
            ("sum positive wheel power", "sum regenerated wheel power", "1"),
            0,
            1e-3,
            _power_balance,
            measured=("battery.voltage", "battery.current"),
        ),
        ResidualSpec(
            "battery_voltage",
            ("battery.voltage", "battery.current", "battery.soc"),
            ("OCV(soc) hats", "I", "I low-passed 10 s", "I 60 s", "I 300 s"),
            0,
            # the voltage sensor's noise (0.01 V a sample): a fit closer than that to
            # its training missions says nothing about the next mission's model error
            0.01,
            _battery_voltage,
            measured=("battery.voltage",),
        ),
    ]
    motion = ("imu.accel.x", "imu.gyro.z")
    for w in WHEELS:
        out.append(
            ResidualSpec(
                f"wheel.{w}.electrical",
                tuple(f"wheel.{w}.{k}" for k in ("voltage", "speed", "temp", "current")),
                ("u", "omega", "1"),
                0,
                1e-4,
                _electrical(w),
                measured=(f"wheel.{w}.current",),
            )
        )
    for w in WHEELS:
        out.append(
            ResidualSpec(
                f"wheel.{w}.load",
                (f"wheel.{w}.speed", f"wheel.{w}.current", *motion),
                _LOAD_REGRESSORS,
                0,
                1e-4,
                _load(w),
                measured=(f"wheel.{w}.current",),
            )
        )
    for w in WHEELS:
        # The viscous part of the wheel's load (omega), re-estimated over a window.
        out.append(
            ResidualSpec(
                f"wheel.{w}.drag",
                (f"wheel.{w}.speed", f"wheel.{w}.current", *motion),
                _LOAD_REGRESSORS,
                0,
                1e-4,
                _load(w),
                ratio=(1, 2),
                measured=(f"wheel.{w}.current",),
            )
        )
    for side, (front, rear) in (("left", ("fl", "rl")), ("right", ("fr", "rr"))):
        needs = tuple(f"wheel.{w}.{k}" for w in (front, rear) for k in ("speed", "current"))
        out.append(
            ResidualSpec(
                f"side.{side}.load",
                (*needs, *motion),
                _LOAD_REGRESSORS,
                0,
                1e-4,
                _side_load(front, rear),
                measured=tuple(c for c in needs if c.endswith(".current")),
            )
        )
    out += [
        ResidualSpec(
            "drive.load",
            (*_wheel_channels("speed", "current"), *motion),
            tuple(_LOAD_REGRESSORS[i] for i in (0, 1, 2, 3, 4, 6, 7)),
            0,
            1e-4,
            _drive_load,
            measured=_wheel_channels("current"),
        ),
        # The mass-proportional part (rolling, inertia, slope): the robot's load ratio.
        ResidualSpec(
            "drive.mass",
            (*_wheel_channels("speed", "current"), *motion),
            tuple(_LOAD_REGRESSORS[i] for i in (0, 1, 2, 3, 4, 6, 7)),
            0,
            1e-3,
            _drive_load,
            ratio=(1, 3, 4),
            measured=_wheel_channels("current"),
        ),
        ResidualSpec(
            "odometry.yaw_gyro",
            (*_wheel_channels("speed"), "imu.gyro.z"),
            ("right - left encoder speed", "1"),
            0,
            1e-5,
            _yaw,
            measured=("imu.gyro.z",),
        ),
        ResidualSpec(
            "wheels.left_pair",
            ("wheel.fl.speed", "wheel.rl.speed"),
            ("1",),
            0,
            1e-4,
            _pair("fl", "rl"),
        ),
        ResidualSpec(
            "wheels.right_pair",
            ("wheel.fr.speed", "wheel.rr.speed"),
            ("1",),
            0,
            1e-4,
            _pair("fr", "rr"),
        ),
        ResidualSpec(
            "gnss.speed_odometry",
            (*_wheel_channels("speed"), "gnss.speed"),
            ("|mean omega| 0.1 s earlier", "|mean omega| 0.2 s earlier", "1"),
            0,
            1e-4,
            _gnss_speed,
            measured=("gnss.speed",),
        ),
        ResidualSpec("gnss.cn0", ("gnss.cn0",), ("1",), -1, 0.05, _level("gnss.cn0")),
        # Two satellites: another mission's sky has a couple more or fewer in view than
        # the training missions' (a floor of 0.25 read one fewer as z = 4 at every step).
        ResidualSpec("gnss.sats", ("gnss.sats",), ("1",), -1, 2.0, _level("gnss.sats")),
        ResidualSpec("gnss.no_fix", ("gnss.east",), ("1",), 1, 0.02, _no_fix),
    ]
    return tuple(out)


SPECS: tuple[ResidualSpec, ...] = _specs()
RESIDUALS: tuple[str, ...] = tuple(s.name for s in SPECS)
_BY_NAME = {s.name: s for s in SPECS}


def residual_spec(name: str) -> ResidualSpec:
    """The residual called ``name``, with a clear error for an unknown one."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise ValueError(
            f"residual Teacher: unknown residual {name!r}; choose from {', '.join(RESIDUALS)}"
        ) from None


def least_squares(a: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Ordinary least squares ``argmin_b |A b - y|`` over the rows where both are finite.

    Columns are scaled to unit RMS before the solve (conditioning; the solution is the
    same) and the minimum-norm solution is taken for collinear columns.

    Examples
    --------
    >>> a = np.c_[np.arange(5.0), np.ones(5)]
    >>> least_squares(a, 2 * np.arange(5.0) + 1).round(6).tolist()
    [2.0, 1.0]
    """
    a = np.asarray(a, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    ok = np.isfinite(y) & np.isfinite(a).all(axis=1)
    if ok.sum() < a.shape[1]:
        raise ValueError(
            f"least squares: {int(ok.sum())} usable rows for {a.shape[1]} coefficients"
        )
    a, y = a[ok], y[ok]
    norm = np.sqrt(np.mean(a * a, axis=0))
    norm[norm == 0] = 1.0
    b, *_ = np.linalg.lstsq(a / norm, y, rcond=None)
    return b / norm


def _robust_centre_scale(r: np.ndarray, floor: float, tail: float) -> tuple[float, float]:
    """Median, and the larger of 1.4826 MAD and the ``tail`` quantile of ``|r - median|``
    divided by the normal's (so a heavy-tailed residual is not over-trusted)."""
    from scipy.stats import norm

    r = r[np.isfinite(r)]
    if r.size == 0:
        return 0.0, max(floor, 1e-12)
    med = float(np.median(r))
    dev = np.abs(r - med)
    mad = 1.4826 * float(np.median(dev))
    q = float(np.quantile(dev, tail)) / float(norm.ppf(0.5 + 0.5 * tail))
    return med, max(mad, q, floor, 1e-12)


def _smooth_missing(r: np.ndarray, n: float, start: float) -> np.ndarray:
    """Causal EMA over the finite entries only; NaN stays NaN where ``r`` is NaN."""
    ok = np.isfinite(r)
    out = np.full_like(r, np.nan)
    if ok.any():
        out[ok] = ema(r[ok], n, start)
    return out


def _median(r: np.ndarray) -> float:
    r = r[np.isfinite(r)]
    return float(np.median(r)) if r.size else 0.0


class ResidualTeacher:
    """Physics-residual Teacher (see the module docstring).

    Parameters
    ----------
    channels : sequence of str
        The recording's channel names (columns of every series it fits or scores).
    residuals : sequence of str, optional
        Which residuals to use (default: all of :data:`RESIDUALS`); their channels must
        all be among ``channels``.
    smooth : float
        Time constant (steps) of the causal moving average of every residual.
    holdout : float
        Fraction at the end of each training series used for calibration only.
    combine : {"max", "rms", "sumsq"}
        How the standardised residuals make one score per step.
    soc_knots : int
        Most knots of the OCV(soc) curve (fewer where the training charges are too
        close together for them: :func:`soc_knots`).
    warmup : int
        Steps at the start of each training series left out of the fit (filters
        starting up).
    tail : float
        Quantile of the nominal ``|r - median|`` that sets the scale when it exceeds
        the MAD's (heavy tails), in (0.5, 1).
    ratio_smooth : float
        Window (steps, EMA time constant) of the parameter-estimate residuals.
    """

    kind = "residual"

    def __init__(
        self,
        channels: Sequence[str],
        *,
        residuals: Sequence[str] | None = None,
        smooth: float = 25.0,
        holdout: float = 0.25,
        combine: str = "max",
        soc_knots: int = 6,
        warmup: int = 50,
        tail: float = 0.99,
        ratio_smooth: float = 500.0,
    ) -> None:
        self.channels = check_channels(channels)
        names = RESIDUALS if residuals is None else tuple(residuals)
        if not names:
            raise ValueError("residual Teacher: residuals must name at least one residual")
        if len(set(names)) != len(names):
            raise ValueError(f"residual Teacher: residuals listed twice in {list(names)}")
        self.specs = tuple(residual_spec(n) for n in names)
        index = {c: i for i, c in enumerate(self.channels)}
        for spec in self.specs:
            for c in spec.needs:
                if c not in index:
                    raise ValueError(
                        f"residual Teacher: needs channel {c!r} (residual {spec.name!r}), "
                        f"which the channels given lack"
                    )
        self._index = index
        if not (isinstance(smooth, int | float) and np.isfinite(smooth) and smooth >= 1):
            raise ValueError(f"residual Teacher: smooth must be a number >= 1, got {smooth!r}")
        if not (isinstance(holdout, int | float) and 0.0 < holdout < 1.0):
            raise ValueError(f"residual Teacher: holdout must be in (0, 1), got {holdout!r}")
        if combine not in COMBINES:
            raise ValueError(
                f"residual Teacher: combine must be one of {COMBINES}, got {combine!r}"
            )
        if isinstance(soc_knots, bool) or int(soc_knots) != soc_knots or soc_knots < 2:
            raise ValueError(
                f"residual Teacher: soc_knots must be an integer >= 2, got {soc_knots}"
            )
        if isinstance(warmup, bool) or int(warmup) != warmup or warmup < 0:
            raise ValueError(f"residual Teacher: warmup must be an integer >= 0, got {warmup}")
        if not (isinstance(tail, int | float) and 0.5 < tail < 1.0):
            raise ValueError(f"residual Teacher: tail must be in (0.5, 1), got {tail!r}")
        if not (
            isinstance(ratio_smooth, int | float)
            and np.isfinite(ratio_smooth)
            and ratio_smooth >= 1
        ):
            raise ValueError(
                f"residual Teacher: ratio_smooth must be a number >= 1, got {ratio_smooth!r}"
            )
        self.tail = float(tail)
        self.ratio_smooth = float(ratio_smooth)
        self.smooth = float(smooth)
        self.holdout = float(holdout)
        self.combine = combine
        self.n_soc_knots = int(soc_knots)
        self.warmup = int(warmup)
        self.soc_knots_: np.ndarray | None = None
        self.coef_: dict[str, np.ndarray] = {}
        self.eps_: np.ndarray | None = None
        self.start_: np.ndarray | None = None
        self.centre_: np.ndarray | None = None
        self.scale_: np.ndarray | None = None
        self.last_score_stats: dict[str, float] = {}
        self.fit_seconds = 0.0

    @property
    def residual_names(self) -> tuple[str, ...]:
        """Names of the residuals this Teacher uses, in score order."""
        return tuple(s.name for s in self.specs)

    @property
    def min_length(self) -> int:
        """Shortest series it can fit on or score."""
        return 2

    # ------------------------------------------------------------------ fitting
    def _raw(self, x: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        sig = _Signals(x, self._index, self.soc_knots_)
        return [spec.build(sig) for spec in self.specs]

    def fit(
        self,
        series: Sequence[np.ndarray],
        *,
        seed: int = 0,
        time_budget_s: float | None = None,
        progress: bool = False,
    ) -> ResidualTeacher:
        """Identify every residual's coefficients and its nominal scale.

        ``seed``, ``time_budget_s`` and ``progress`` are accepted for the common
        interface: the fit is deterministic and takes well under a second per hour
        of recording.
        """
        t0 = time.perf_counter()
        if len(series) == 0:
            raise ValueError("residual Teacher: no training series given")
        xs = [
            check_series(x, len(self.channels), 4, f"training series {i}")
            for i, x in enumerate(series)
        ]
        splits = [max(2, round((1.0 - self.holdout) * x.shape[0])) for x in xs]
        for i, (x, k) in enumerate(zip(xs, splits, strict=True)):
            if k <= self.warmup or k >= x.shape[0]:
                raise ValueError(
                    f"training series {i}: {x.shape[0]} steps is too short to fit after "
                    f"{self.warmup} warm-up steps and hold {self.holdout:.0%} out"
                )
        if "battery.soc" in self._index:
            soc = np.concatenate([forward_fill(x[:, [self._index["battery.soc"]]]) for x in xs])
            # Knots at quantiles: data near every knot, whatever the missions' charges.
            self.soc_knots_ = soc_knots(soc[:, 0], self.n_soc_knots)
        raws = [self._raw(x) for x in xs]
        self.coef_ = {}
        pairs = list(zip(raws, splits, strict=True))
        for j, spec in enumerate(self.specs):
            a = np.concatenate([r[j][1][self.warmup : k] for r, k in pairs])
            y = np.concatenate([r[j][0][self.warmup : k] for r, k in pairs])
            try:
                self.coef_[spec.name] = least_squares(a, y)
            except ValueError as exc:
                raise ValueError(f"residual Teacher: residual {spec.name!r}: {exc}") from None
        eps = np.zeros(len(self.specs))
        for j, spec in enumerate(self.specs):
            if spec.ratio:
                phi = np.concatenate([self._phi(r[j], spec)[self.warmup : k] for r, k in pairs])
                # Regularises the estimate where the model predicts no such load (at rest).
                eps[j] = max(0.1 * float(np.mean(phi * phi)), 1e-12)
        self.eps_ = eps
        # The smoothing starts from the residual's typical value, not from its first
        # sample (which may be a start-up transient).
        self.start_ = np.array(
            [
                _median(
                    np.concatenate([self._unsmoothed(r[j], j)[self.warmup : k] for r, k in pairs])
                )
                for j in range(len(self.specs))
            ]
        )
        centre, scale = [], []
        for j, spec in enumerate(self.specs):
            held = np.concatenate([self._smoothed(r[j], j)[k:] for r, k in pairs])
            c, s = _robust_centre_scale(held, spec.floor, self.tail)
            centre.append(c)
            scale.append(s)
        self.centre_ = np.array(centre)
        self.scale_ = np.array(scale)
        self.fit_seconds = time.perf_counter() - t0
        return self

    def _phi(self, ya: tuple[np.ndarray, np.ndarray], spec: ResidualSpec) -> np.ndarray:
        cols = list(spec.ratio)
        return ya[1][:, cols] @ self.coef_[spec.name][cols]

    def _unsmoothed(self, ya: tuple[np.ndarray, np.ndarray], j: int) -> np.ndarray:
        spec = self.specs[j]
        y, a = ya
        r = y - a @ self.coef_[spec.name]
        if spec.ratio:
            if self.eps_ is None:
                raise ValueError("residual Teacher: not fitted")
            phi = self._phi(ya, spec)
            ok = np.isfinite(r)
            rp = np.where(ok, r * phi, 0.0)
            pp = np.where(ok, phi * phi, 0.0)
            n = self.ratio_smooth
            r = ema(rp, n, 0.0) / (ema(pp, n, 0.0) + self.eps_[j])
        return r

    def _smoothed(self, ya: tuple[np.ndarray, np.ndarray], j: int) -> np.ndarray:
        if self.start_ is None:
            raise ValueError("residual Teacher: not fitted")
        return _smooth_missing(self._unsmoothed(ya, j), self.smooth, float(self.start_[j]))

    # ------------------------------------------------------------------ scoring
    def residuals(self, x: np.ndarray) -> np.ndarray:
        """(T, R) standardised residuals (signed, before clipping; NaN where missing)."""
        if self.centre_ is None or self.scale_ is None:
            raise ValueError("residual Teacher: not fitted")
        x = check_series(x, len(self.channels), self.min_length)
        raw = self._raw(x)
        z = np.stack([self._smoothed(r, j) for j, r in enumerate(raw)], 1)
        return (z - self.centre_) / self.scale_

    def _exceedance(self, z: np.ndarray) -> np.ndarray:
        """(T, R) what each residual adds to the score: ``|z|``, or only its side."""
        side = np.array([s.side for s in self.specs], dtype=np.float64)
        e = np.where(side == 0, np.abs(z), np.clip(z * np.where(side == 0, 1.0, side), 0, None))
        return np.where(np.isfinite(e), e, 0.0)

    def channel_attribution(self, x: np.ndarray, *, blame: str = "needs") -> np.ndarray:
        """(T, C) per step and channel: each residual's exceedance (what it adds to the
        score) spread evenly over the channels it is blamed on.

        ``blame = "needs"`` (default): every channel the residual reads.
        ``"measured"``: the channels of the quantity the relation predicts
        (``ResidualSpec.measured``: the battery's power for the power balance, a
        wheel's current for its load); a fault in a predicting channel (an encoder's
        speed, the gyro in a load's motion terms) is then blamed on the predicted one.
        ``"both"``: half each. A residual reads its channels together and cannot say
        which of them moved. The default was chosen on validation missions
        (docs/method.md, "Which channels: explanations").
        """
        if blame not in BLAMES:
            raise ValueError(f"residual Teacher: blame must be one of {BLAMES}, got {blame!r}")
        e = self._exceedance(self.residuals(x))
        M = np.zeros((len(self.specs), len(self.channels)))
        for j, spec in enumerate(self.specs):
            parts = {"measured": [spec.measured or spec.needs], "needs": [spec.needs]}
            parts["both"] = parts["measured"] + parts["needs"]
            for chans in parts[blame]:
                for c in chans:
                    M[j, self._index[c]] += 1.0 / len(chans) / len(parts[blame])
        return e @ M

    def score(self, x: np.ndarray) -> np.ndarray:
        """(T,) anomaly score, one finite value per step; higher is more anomalous."""
        t0 = time.perf_counter()
        z = self.residuals(x)
        e = self._exceedance(z)
        if self.combine == "max":
            s = e.max(axis=1)
        elif self.combine == "rms":
            s = np.sqrt(np.mean(e * e, axis=1))
        else:
            s = np.sum(e * e, axis=1)
        dt = time.perf_counter() - t0
        n = float(z.shape[0])
        self.last_score_stats = {
            "steps": n,
            "channel_steps": n * len(self.channels),
            "seconds": dt,
            "throughput": n * len(self.channels) / max(dt, 1e-9),
            "steps_per_s": n / max(dt, 1e-9),
        }
        return s

    # ------------------------------------------------------------------ artifacts
    def save(self, directory: Path) -> None:
        """Write ``faultbed.json`` and ``residual.npz`` into ``directory``."""
        if self.centre_ is None or self.scale_ is None:
            raise ValueError("residual Teacher: cannot save an unfitted Teacher")
        directory = Path(directory)
        write_manifest(
            directory,
            self.kind,
            self.channels,
            residuals=list(self.residual_names),
            regressors={s.name: list(s.regressors) for s in self.specs},
            smooth=self.smooth,
            holdout=self.holdout,
            combine=self.combine,
            soc_knots=self.n_soc_knots,
            warmup=self.warmup,
            tail=self.tail,
            ratio_smooth=self.ratio_smooth,
            fit_seconds=self.fit_seconds,
        )
        arrays = {f"coef.{n}": c for n, c in self.coef_.items()}
        arrays["centre"], arrays["scale"] = self.centre_, self.scale_
        arrays["ratio_eps"] = self.eps_
        arrays["start"] = self.start_
        if self.soc_knots_ is not None:
            arrays["soc_knots"] = self.soc_knots_
        tmp = directory / (ARRAYS + ".tmp.npz")
        np.savez(tmp, **arrays)
        tmp.replace(directory / ARRAYS)

    @classmethod
    def load(cls, directory: Path) -> ResidualTeacher:
        """Load a Teacher saved by :meth:`save`; refuses anything else."""
        directory = Path(directory)
        doc = read_manifest(directory, cls.kind)
        where = directory / "faultbed.json"
        try:
            t = cls(
                doc["channels"],
                residuals=doc["residuals"],
                smooth=doc["smooth"],
                holdout=doc["holdout"],
                combine=doc["combine"],
                soc_knots=doc["soc_knots"],
                warmup=doc["warmup"],
                tail=doc["tail"],
                ratio_smooth=doc["ratio_smooth"],
            )
        except KeyError as exc:
            raise ValueError(f"{where}: missing field {exc}") from None
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{where}: {exc}") from None
        path = directory / ARRAYS
        if not path.is_file():
            raise OSError(f"{path}: missing (the residual Teacher's arrays)")
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: np.asarray(z[k]) for k in z.files}
        except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
            raise ValueError(f"{path}: not a plain .npz of arrays ({exc})") from None
        n_res = len(t.specs)
        expect: dict[str, tuple[int, ...]] = {
            "centre": (n_res,),
            "scale": (n_res,),
            "ratio_eps": (n_res,),
            "start": (n_res,),
        }
        if any(s.name == "battery_voltage" for s in t.specs):
            k = arrays.get("soc_knots")
            # 2 to soc_knots knots: those closer than SOC_KNOT_SPACING were merged
            n = k.shape[0] if k is not None and k.ndim == 1 else 0
            expect["soc_knots"] = (min(max(n, 2), t.n_soc_knots),)
        for name, shape in expect.items():
            a = arrays.get(name)
            if a is None or a.shape != shape:
                got = a.shape if a is not None else "missing"
                raise ValueError(f"{path}: array {name!r} should have shape {shape}, got {got}")
        for name, a in arrays.items():
            if a.dtype != np.float64 or not np.all(np.isfinite(a)):
                raise ValueError(f"{path}: array {name!r} must be finite float64")
        if not np.all(arrays["scale"] > 0):
            raise ValueError(f"{path}: array 'scale' must be positive")
        t.soc_knots_ = arrays.get("soc_knots")
        if t.soc_knots_ is not None and not np.all(np.diff(t.soc_knots_) > 0):
            raise ValueError(f"{path}: array 'soc_knots' must be increasing")
        # The width of each A: built on a two-step dummy series.
        built = t._raw(np.zeros((2, len(t.channels))))
        widths = {s.name: a.shape[1] for s, (_, a) in zip(t.specs, built, strict=True)}
        for s in t.specs:
            a = arrays.get(f"coef.{s.name}")
            if a is None or a.shape != (widths[s.name],):
                got = a.shape if a is not None else "missing"
                raise ValueError(
                    f"{path}: array 'coef.{s.name}' should have shape ({widths[s.name]},), "
                    f"got {got}"
                )
            t.coef_[s.name] = a
        t.centre_, t.scale_ = arrays["centre"], arrays["scale"]
        t.eps_ = arrays["ratio_eps"]
        t.start_ = arrays["start"]
        t.fit_seconds = float(doc.get("fit_seconds", 0.0))
        return t

    def describe(self) -> dict[str, Any]:
        """Coefficients and nominal scales per residual (for reports)."""
        if self.centre_ is None or self.scale_ is None:
            raise ValueError("residual Teacher: not fitted")
        return {
            s.name: {
                "regressors": list(s.regressors),
                "coefficients": self.coef_[s.name].tolist(),
                "centre": float(self.centre_[j]),
                "scale": float(self.scale_[j]),
            }
            for j, s in enumerate(self.specs)
        }
