"""The hooks through which a fault acts on the simulated robot.

The simulator knows no fault by name: a scenario-level fault writes into an
:class:`Effects` before each 50 Hz sample, and the simulator reads every field at that
sample. Each field has a neutral default (no effect). Per-wheel arrays are ordered
fl, fr, rl, rr (see :data:`WHEELS`).
"""

from __future__ import annotations

from dataclasses import MISSING, dataclass, field, fields

import numpy as np

WHEELS: tuple[str, ...] = ("fl", "fr", "rl", "rr")


def as_floats(x) -> list:
    """Plain Python list of an effect's array (an ndarray, or a list a fault assigned).

    Examples
    --------
    >>> as_floats(np.array([1.0, 2.0])), as_floats((3, 4))
    ([1.0, 2.0], [3.0, 4.0])
    """
    if type(x) is np.ndarray:
        return x.tolist()
    return [float(v) for v in x]


def _ones4() -> np.ndarray:
    return np.ones(4, dtype=np.float64)


def _zeros(n: int):
    return lambda: np.zeros(n, dtype=np.float64)


@dataclass(eq=False)
class Effects:
    """Physical and sensor hooks a fault may act through; neutral by default.

    Attributes
    ----------
    payload_extra_kg : float
        Mass added to the payload body (kg); negative removes mass, never below a
        small floor.
    payload_com_offset : ndarray (3,)
        Shift of the payload's centre of mass in the chassis frame (m).
    motor_resistance_scale : ndarray (4,)
        Factor on each motor's winding resistance (1 = nominal).
    motor_kt_scale : ndarray (4,)
        Factor on each motor's torque/back-EMF constant (1 = nominal; <1 = weakened
        magnets).
    wheel_friction_scale : ndarray (4,)
        Factor on each wheel's sliding friction with the ground.
    wheel_radius_scale : ndarray (4,)
        Factor on each wheel's effective rolling radius (a deflated tyre < 1). It
        scales the wheel's collision geom (the robot really rolls slower for the
        same wheel speed) while odometry keeps assuming the nominal radius.
    bearing_drag : ndarray (4,)
        Extra viscous torque on each wheel axle (N·m·s/rad), opposing wheel speed.
    parasitic_conductance : float
        Conductance (1/ohm) of a parasitic load across the battery terminals: it
        draws ``V * parasitic_conductance`` amperes extra.
    battery_resistance_scale : float
        Factor on the battery's internal (ohmic and RC) resistance.
    imu_gyro_bias : ndarray (3,)
        Extra gyro bias (rad/s), body frame.
    imu_accel_bias : ndarray (3,)
        Extra accelerometer bias (m/s^2), body frame.
    gnss_cn0_suppression_db : float
        Drop of the received carrier-to-noise density (dB): jamming or obstruction.
        Fewer satellites, higher HDOP, fix 3 -> 2 -> 0 as it grows.
    gnss_offset_enu : ndarray (3,)
        Offset added to the reported GNSS position, east/north/up (m): spoofing.
    encoder_dropout : ndarray (4,) of bool
        Wheels whose encoder reads 0: ``wheel.*.speed`` is 0, and odometry, which is
        computed from the encoders, sees a stopped wheel.
    wheel_lock : ndarray (4,) of bool
        Wheels whose axle is blocked (a seized brake or gearbox): a large viscous
        torque holds them; the motor, still driven, draws its stall current.
    motor_open : ndarray (4,) of bool
        Motors gone open-circuit: no current, no torque, no back-EMF braking.
    motor_torque_scale : ndarray (4,)
        Each motor's torque limit as a fraction of its peak (torque constant times
        the driver's current limit; 1 = nominal): the current saturates there.
    command_delay_samples : int
        The (v, w) command reaches the wheel driver this many 20 ms samples late; the
        ``cmd.*`` channels still record it when it was sent.
    frozen_channels : set of str
        Channel names that hold their last recorded value (a stuck sensor).
    sensor : list of sim.sensors.SensorEffect
        Generic sensor faults on what channels read (:mod:`sim.sensors`): bias, gain,
        noise, stuck, dropout, delay, quantise, spike; derived channels follow.

    Examples
    --------
    >>> e = Effects()
    >>> e.is_neutral()
    True
    >>> e.motor_kt_scale[1] = 0.5
    >>> e.frozen_channels.add("imu.gyro.z")
    >>> e.is_neutral()
    False
    >>> e.reset(); e.is_neutral(), e == Effects()
    (True, True)
    """

    payload_extra_kg: float = 0.0
    payload_com_offset: np.ndarray = field(default_factory=_zeros(3))
    motor_resistance_scale: np.ndarray = field(default_factory=_ones4)
    motor_kt_scale: np.ndarray = field(default_factory=_ones4)
    wheel_friction_scale: np.ndarray = field(default_factory=_ones4)
    wheel_radius_scale: np.ndarray = field(default_factory=_ones4)
    bearing_drag: np.ndarray = field(default_factory=_zeros(4))
    parasitic_conductance: float = 0.0
    battery_resistance_scale: float = 1.0
    imu_gyro_bias: np.ndarray = field(default_factory=_zeros(3))
    imu_accel_bias: np.ndarray = field(default_factory=_zeros(3))
    gnss_cn0_suppression_db: float = 0.0
    gnss_offset_enu: np.ndarray = field(default_factory=_zeros(3))
    encoder_dropout: np.ndarray = field(default_factory=lambda: np.zeros(4, dtype=bool))
    wheel_lock: np.ndarray = field(default_factory=lambda: np.zeros(4, dtype=bool))
    motor_open: np.ndarray = field(default_factory=lambda: np.zeros(4, dtype=bool))
    motor_torque_scale: np.ndarray = field(default_factory=_ones4)
    command_delay_samples: int = 0
    frozen_channels: set[str] = field(default_factory=set)
    sensor: list = field(default_factory=list)

    def __post_init__(self) -> None:
        # The arrays this object owns: reset() refills these in place, so an array a
        # caller assigned to a field is never overwritten by a reset.
        self._owned = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, np.ndarray):
                own = value.copy()
                setattr(self, f.name, own)
                self._owned[f.name] = own

    def reset(self) -> None:
        """Restore every field to its neutral value, in place (own arrays are reused)."""
        for f in fields(self):
            default = f.default_factory() if f.default is MISSING else f.default
            own = self._owned.get(f.name)
            if own is not None:
                own[...] = default
                setattr(self, f.name, own)
            elif isinstance(default, set):
                current = getattr(self, f.name)
                if isinstance(current, set):
                    current.clear()
                else:
                    setattr(self, f.name, default)
            else:
                setattr(self, f.name, default)

    def is_neutral(self) -> bool:
        """True when no field differs from its neutral default."""
        return self == Effects()

    def __eq__(self, other: object) -> bool:
        """Field-by-field equality (arrays compared element-wise)."""
        if not isinstance(other, Effects):
            return NotImplemented
        for f in fields(self):
            a, b = getattr(self, f.name), getattr(other, f.name)
            if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
                if not np.array_equal(np.asarray(a), np.asarray(b)):
                    return False
            elif a != b:
                return False
        return True

    __hash__ = None  # mutable
