"""The 50 Hz simulator: physics substeps, motors, battery and sensors, one row a sample.

:class:`Simulator` owns a compiled :class:`~sim.robot.RobotPhysics` and the models of
the motors, battery, IMU and GNSS. :meth:`Simulator.step` takes a (v, w) command and
an :class:`~sim.effects.Effects`, writes every effect into the MuJoCo model (payload
mass and centre of mass, wheel friction and radius, bearing drag, motor gains), runs
the wheel-speed driver, four 5 ms physics substeps, and returns the channel row in
:data:`~sim.channels.CHANNELS` order.

The simulator draws from the generators it is given (:class:`SimStreams`: terrain,
IMU, GNSS, motor noise) and knows no seed, mission or fault. Every sample consumes the
same random numbers whatever the effects, so a faulty run and its fault-free twin are
identical to the byte until the first fault.

How each effect acts:

- ``payload_extra_kg`` / ``payload_com_offset``: ``model.body_mass`` /
  ``body_inertia`` / ``body_ipos`` of the payload body (no recompile).
- ``motor_resistance_scale`` / ``motor_kt_scale``: the motor law (actuator gain and
  bias, the reported current and torque, copper losses).
- ``wheel_friction_scale``: the wheel geom's sliding friction (terrain patch x scale).
- ``wheel_radius_scale``: the wheel sphere's radius (``geom_size`` and
  ``geom_rbound``); odometry keeps the nominal radius, so it misreads distance.
- ``bearing_drag``: extra viscous damping of the wheel joint (``dof_damping``).
- ``parasitic_conductance`` / ``battery_resistance_scale``: the battery circuit.
- ``imu_*_bias``, ``gnss_*``: the sensor models; ``encoder_dropout``: the encoder
  reads 0 (the driver and odometry see it).
- ``frozen_channels`` is not read here: it acts on the channel row after the step
  (:class:`~sim.observation.FreezeChannels`).
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass, field

import mujoco
import numpy as np
from faultbed.sim.battery import Battery, BatteryParams
from faultbed.sim.channels import CHANNELS
from faultbed.sim.controller import WheelDriver
from faultbed.sim.effects import Effects, as_floats
from faultbed.sim.gnss import Gnss, GnssParams
from faultbed.sim.imu import Imu, ImuParams
from faultbed.sim.motor import COPPER_ALPHA, MotorParams
from faultbed.sim.noise import NormalRows
from faultbed.sim.robot import (
    MIN_PAYLOAD_KG,
    RobotGeometry,
    RobotPhysics,
    make_physics,
    payload_inertia,
)
from faultbed.sim.sensors import SensorState, apply_sensors
from faultbed.sim.terrain import Terrain, TerrainParams

from faultbed.clock import SAMPLE_PERIOD_S

SUBSTEPS = 4  # physics substeps of 5 ms per sample
SETTLE_S = 0.6  # time the robot settles on the ground before t = 0
#: Extra axle damping (N·m·s/rad) of a locked wheel: it turns at about a thousandth of
#: the driver's stall torque per rad/s, blocked for any purpose the channels can show.
LOCK_DAMPING = 1000.0
#: The longest command delay (samples: 10 s) the history keeps.
MAX_COMMAND_DELAY = 500


@dataclass(frozen=True)
class SimStreams:
    """The simulator's own random generators, one per concern.

    A mission spawns these with its other streams from one seed (see
    ``faultbed.scenarios.mission``); :meth:`from_seed` is for using the simulator alone.

    Attributes
    ----------
    terrain : numpy.random.Generator
        Heights, bumps and friction patches of the generated ground.
    imu, gnss, motor : numpy.random.Generator
        Sensor noise and errors of the IMU, the GNSS receiver, and the wheel and
        battery channels.
    """

    terrain: np.random.Generator
    imu: np.random.Generator
    gnss: np.random.Generator
    motor: np.random.Generator

    @classmethod
    def from_seed(cls, seed: int) -> SimStreams:
        """Independent generators spawned once from ``SeedSequence(seed)``, in field order.

        Examples
        --------
        >>> a, b = SimStreams.from_seed(3), SimStreams.from_seed(3)
        >>> float(a.gnss.normal()) == float(b.gnss.normal())
        True
        """
        children = np.random.SeedSequence(int(seed)).spawn(len(dataclasses.fields(cls)))
        return cls(*(np.random.default_rng(c) for c in children))


@dataclass
class SimConfig:
    """Everything the simulator needs besides its random generators (plain values).

    Attributes
    ----------
    terrain : TerrainParams
        The ground; ``None`` fields are not allowed (use ``slope_deg=0`` for flat).
    payload_kg : float
        Nominal payload mass (kg).
    battery_soc : float
        State of charge at t = 0 (0..1).
    ambient_temp_c : float
        Ambient temperature (°C).
    start_yaw : float
        Heading at t = 0 (rad, ccw from east).
    flat : bool
        Use an exact plane instead of a heightfield (fastest; ignores ``terrain``
        heights, keeps its friction patches).
    rolling_resistance : float
        Rolling-resistance coefficient C_rr of the tyres (pneumatic tyres on paving,
        0.01-0.03). Each wheel is resisted by C_rr * (M g / 4) * r, M the total mass
        with payload, so extra load costs current even when driving straight.
    """

    terrain: TerrainParams = field(default_factory=TerrainParams)
    payload_kg: float = 10.0
    battery_soc: float = 0.9
    ambient_temp_c: float = 20.0
    start_yaw: float = 0.0
    flat: bool = False
    rolling_resistance: float = 0.015
    # Robot parameters: geometry describes robot.xml (not a way to change it); the
    # motor, battery and sensor parameters are the models' own and may be changed.
    geometry: RobotGeometry = field(default_factory=RobotGeometry)
    motor: MotorParams = field(default_factory=MotorParams)
    battery: BatteryParams = field(default_factory=BatteryParams)
    imu: ImuParams = field(default_factory=ImuParams)
    gnss: GnssParams = field(default_factory=GnssParams)


class Simulator:
    """One robot in one world, advanced one 50 Hz sample per :meth:`step`.

    Examples
    --------
    >>> from faultbed.sim.channels import CHANNEL_INDEX
    >>> from faultbed.sim.terrain import TerrainParams
    >>> flat = SimConfig(terrain=TerrainParams(size_m=30, slope_deg=0, bumps=0))
    >>> s = Simulator(flat, SimStreams.from_seed(1))
    >>> row = s.step(0.0, 0.0, Effects())
    >>> row.shape == (len(CHANNELS),) and 9.5 < float(row[CHANNEL_INDEX["imu.accel.z"]]) < 10.1
    True
    """

    def __init__(self, config: SimConfig, streams: SimStreams):
        if not isinstance(streams, SimStreams):
            raise ValueError(
                f"streams: expected SimStreams (SimStreams.from_seed(seed)), got {streams!r}"
            )
        self.config = cfg = config
        self.terrain = Terrain.generate(cfg.terrain, streams.terrain)
        self.physics: RobotPhysics = make_physics(None if cfg.flat else self.terrain)
        self.imu = Imu(streams.imu, cfg.imu, SAMPLE_PERIOD_S)
        self.gnss = Gnss(streams.gnss, cfg.gnss, SAMPLE_PERIOD_S, 0.5 * cfg.terrain.size_m)
        self._noise = NormalRows(streams.motor, 11)
        # Sensor faults draw from their own generators, keyed by this mission's seed.
        self._sensor_state = SensorState(getattr(streams.motor.bit_generator, "seed_seq", None))
        self._prev_row: list[float] | None = None
        self._cmd_history: deque[tuple[float, float]] = deque(maxlen=MAX_COMMAND_DELAY + 1)
        self._tscale_now = [1.0] * 4
        geo, mp = cfg.geometry, cfg.motor
        self.driver = WheelDriver(
            geo.wheel_radius,
            geo.track_eff,
            mp.torque_constant,
            mp.resistance,
            mp.current_limit,
            dt=SAMPLE_PERIOD_S,
        )
        self.battery = Battery(cfg.battery, cfg.battery_soc, cfg.ambient_temp_c)
        self.motor_temp = [cfg.ambient_temp_c] * 4
        self._cache_indices()
        self._place()
        self.k = 0
        self.t = 0.0
        self.cmd = (0.0, 0.0)
        self._settle()

    # ------------------------------------------------------------------ set-up
    def _cache_indices(self) -> None:
        p = self.physics
        self.m = p.model.ptr
        self.d = p.data.ptr
        self._wheel_geoms = p.wheel_geom_ids()
        self._wheel_dofs = p.wheel_dof_ids()
        self._wheel_qpos = p.wheel_qpos_ids()
        self._motors = p.motor_ids()
        self._payload = p.body_id("payload")
        self._base_payload_ipos = self.m.body_ipos[self._payload].copy()
        self._base_damping = [float(self.m.dof_damping[i]) for i in self._wheel_dofs]
        self._base_radius = [float(self.m.geom_size[g, 0]) for g in self._wheel_geoms]
        # RobotGeometry describes robot.xml (odometry and kinematics use it): they agree.
        if any(abs(r - self.config.geometry.wheel_radius) > 1e-9 for r in self._base_radius):
            raise ValueError(
                f"geometry.wheel_radius: {self.config.geometry.wheel_radius} differs from "
                f"robot.xml's wheel radius {self._base_radius[0]}"
            )
        self._base_rbound = [float(self.m.geom_rbound[g]) for g in self._wheel_geoms]
        self._s_acc = p.sensor_slice("imu_accel").start
        self._s_gyro = p.sensor_slice("imu_gyro").start
        if self._s_gyro != self._s_acc + 3:
            raise ValueError("robot.xml: the gyro must follow the accelerometer")
        self._s_quat = p.sensor_slice("imu_quat").start
        self._s_gpos = p.sensor_slice("gnss_pos").start
        self._s_gvel = p.sensor_slice("gnss_vel").start
        self._mocap = p.ground_mocap_ids()
        m, d = self.m, self.d
        # Views into MuJoCo's memory, built once (valid for the model's lifetime).
        self._wheel_geoms_arr = np.array(self._wheel_geoms)
        self._v_geom_xpos = d.geom_xpos
        self._v_mocap_pos, self._v_mocap_quat = d.mocap_pos, d.mocap_quat
        self._v_friction = m.geom_friction[:, 0]
        self._v_size = m.geom_size[:, 0]
        self._v_rbound = m.geom_rbound
        self._v_damping = m.dof_damping
        self._v_gain = m.actuator_gainprm[:, 0]
        self._v_bias = m.actuator_biasprm[:, 2]
        self._v_ctrl = d.ctrl
        self._v_qfrc = d.qfrc_applied
        self._v_qpos = d.qpos
        self._v_sensordata = d.sensordata
        self._v_imu = d.sensordata[self._s_acc : self._s_acc + 6]
        self._acc = np.zeros(6)
        self._radius_now = [1.0, 1.0, 1.0, 1.0]
        self._mu_now = [-1.0, -1.0, -1.0, -1.0]
        self._drag_now = [0.0, 0.0, 0.0, 0.0]
        self._payload_key = (0.0, 0.0, 0.0, 0.0)
        self._time = 0.0
        # MuJoCo skips body_ipos for bodies whose inertial frame matched the body frame
        # at compile time; the payload's centre of mass must move at run time.
        self.m.body_sameframe[self._payload] = 0
        self._set_payload(0.0, (0.0, 0.0, 0.0))

    def _place(self) -> None:
        d = self.d
        cfg = self.config
        z0 = 0.0 if cfg.flat else self.terrain.height(0.0, 0.0)
        d.qpos[:] = self.m.qpos0
        d.qpos[0:3] = [0.0, 0.0, z0 + self.config.geometry.wheel_radius + 0.02]
        half = 0.5 * cfg.start_yaw
        d.qpos[3:7] = [math.cos(half), 0.0, 0.0, math.sin(half)]
        d.qvel[:] = 0.0
        mujoco.mj_forward(self.m, d)
        self._update_ground()
        mujoco.mj_forward(self.m, d)
        qpos = d.qpos.tolist()
        self._qpos = qpos
        self._counts = self._encoder_counts(qpos)
        self._prev_qw = [qpos[i] for i in self._wheel_qpos]
        self._enc = [0.0, 0.0, 0.0, 0.0]
        self._omega = [0.0, 0.0, 0.0, 0.0]

    def _settle(self) -> None:
        """Let the suspension-free robot come to rest with the motors holding."""
        neutral = Effects()
        for _ in range(round(SETTLE_S / SAMPLE_PERIOD_S)):
            self._physics_step(0.0, 0.0, neutral)
        self.driver.integ = [0.0, 0.0, 0.0, 0.0]

    def _update_ground(self) -> None:
        """Put each wheel's contact plane tangent to the terrain under the wheel."""
        xy = self._v_geom_xpos[self._wheel_geoms_arr, :2].tolist()
        mpos, mquat = self._v_mocap_pos, self._v_mocap_quat
        plane = self.terrain.contact_plane
        flat = self.config.flat
        for i in range(4):
            x, y = xy[i]
            j = self._mocap[i]
            if flat:
                mpos[j] = (x, y, 0.0)
                continue
            h, nx, ny, nz = plane(x, y)
            mpos[j] = (x, y, h)
            # Shortest rotation taking +z to the normal: q ~ (1 + nz, -ny, nx, 0).
            w = 1.0 + nz
            s = 1.0 / math.sqrt(w * w + nx * nx + ny * ny)
            mquat[j] = (w * s, -ny * s, nx * s, 0.0)
        self._wheel_xy = xy

    def _encoder_counts(self, qpos: list[float]) -> list[int]:
        c = self.config.geometry.encoder_cpr / (2.0 * math.pi)
        return [math.floor(qpos[i] * c) for i in self._wheel_qpos]

    def _set_payload(self, extra_kg: float, offset) -> None:
        m = self.m
        mass = max(MIN_PAYLOAD_KG, self.config.payload_kg + float(extra_kg))
        m.body_mass[self._payload] = mass
        m.body_inertia[self._payload] = payload_inertia(mass)
        m.body_ipos[self._payload] = self._base_payload_ipos + np.asarray(offset, dtype=float)

    def _apply_rolling_resistance(self) -> None:
        # Static load share per wheel; tanh keeps the torque smooth through zero speed
        # (a sign() would chatter at rest). Held over the substeps of the sample.
        geo = self.config.geometry
        mass = geo.chassis_mass + 4 * geo.wheel_mass + float(self.m.body_mass[self._payload])
        torque = self.config.rolling_resistance * mass * 9.81 / 4.0
        qfrc, radius = self._v_qfrc, self._v_size
        for i in range(4):
            r = radius[self._wheel_geoms[i]]
            qfrc[self._wheel_dofs[i]] = -torque * r * math.tanh(self._omega[i] / 0.5)

    # ------------------------------------------------------------------ the loop
    def _physics_step(self, cmd_v: float, cmd_w: float, e: Effects) -> tuple[list, list, list]:
        """Write effects, run the driver and the substeps; returns substep-averaged
        accelerometer, gyro, and the four motor voltages.

        Hot loop: model and data arrays are cached views (each attribute access of
        the MuJoCo bindings builds a new array), numbers are plain Python floats.
        """
        m, d = self.m, self.d
        mp = self.config.motor
        # Payload: only touch the model when the effect changes it.
        extra = float(e.payload_extra_kg)
        off = as_floats(e.payload_com_offset)
        key = (extra, off[0], off[1], off[2])
        if key != self._payload_key:
            self._set_payload(extra, off)
            self._payload_key = key
        self._apply_rolling_resistance()
        # Wheels: friction under each wheel, radius, bearing drag, motor law.
        self._update_ground()
        fscale = as_floats(e.wheel_friction_scale)
        rscale = as_floats(e.wheel_radius_scale)
        drag = as_floats(e.bearing_drag)
        kscale = as_floats(e.motor_kt_scale)
        resscale = as_floats(e.motor_resistance_scale)
        lock = as_floats(e.wheel_lock)
        opened = as_floats(e.motor_open)
        tscale = as_floats(e.motor_torque_scale)
        friction = self.terrain.friction
        xy = self._wheel_xy
        fric, size, rbound = self._v_friction, self._v_size, self._v_rbound
        damping, gain, bias = self._v_damping, self._v_gain, self._v_bias
        k0, r0 = mp.torque_constant, mp.resistance
        temps = self.motor_temp
        last_mu, last_drag = self._mu_now, self._drag_now
        k_now = [0.0] * 4
        r_now = [0.0] * 4
        for i in range(4):
            g = self._wheel_geoms[i]
            mu = friction(xy[i][0], xy[i][1]) * fscale[i]
            # Write model parameters only when they change (array writes cost).
            if mu != last_mu[i]:
                if not mu >= 0.0:
                    _bad("wheel_friction_scale", i, fscale[i], ">= 0")
                fric[g] = last_mu[i] = mu
            if rscale[i] != self._radius_now[i]:
                if not 0.3 <= rscale[i] <= 1.5:
                    _bad("wheel_radius_scale", i, rscale[i], "in [0.3, 1.5]")
                size[g] = self._base_radius[i] * rscale[i]
                rbound[g] = self._base_rbound[i] * rscale[i]
                self._radius_now[i] = rscale[i]
            total = drag[i] + (LOCK_DAMPING if lock[i] else 0.0)
            if total != last_drag[i]:
                if not drag[i] >= 0.0:
                    _bad("bearing_drag", i, drag[i], ">= 0")
                damping[self._wheel_dofs[i]] = self._base_damping[i] + total
                last_drag[i] = total
            if not (kscale[i] > 0.01 and resscale[i] > 0.05):
                if not kscale[i] > 0.01:
                    _bad("motor_kt_scale", i, kscale[i], "> 0.01")
                _bad("motor_resistance_scale", i, resscale[i], "> 0.05")
            k = k0 * kscale[i]
            r = r0 * (1.0 + COPPER_ALPHA * (temps[i] - 20.0)) * resscale[i]
            k_now[i], r_now[i] = k, r
            a = self._motors[i]
            if opened[i]:
                gain[a] = bias[a] = 0.0  # an open circuit: no torque, no back-EMF braking
            else:
                gain[a] = k / r
                bias[a] = -k * k / r
            if tscale[i] != self._tscale_now[i]:
                if not 0.0 < tscale[i] <= 1.0:
                    _bad("motor_torque_scale", i, tscale[i], "in (0, 1]")
                limited = tscale[i] < 1.0
                peak = tscale[i] * k0 * mp.current_limit
                m.actuator_forcelimited[a] = limited
                m.actuator_forcerange[a] = (-peak, peak) if limited else (0.0, 0.0)
                self._tscale_now[i] = tscale[i]
        self._k_now, self._r_now = k_now, r_now

        volts = self.driver.voltages(cmd_v, cmd_w, self._enc, self._omega, self.battery.voltage)
        ctrl = self._v_ctrl
        for i in range(4):
            ctrl[self._motors[i]] = volts[i]
        acc, imu = self._acc, self._v_imu
        acc[:] = 0.0
        step = mujoco.mj_step
        for _ in range(SUBSTEPS):
            step(m, d)
            np.add(acc, imu, out=acc)  # accelerometer then gyro, contiguous
        # MuJoCo resets the state (time back to 0) if the integration diverged.
        if d.time < self._time:
            raise ValueError(
                f"simulation diverged at t = {self.t:.2f} s; "
                "an effect or parameter is out of the physical range"
            )
        self._time = d.time
        a = (acc * (1.0 / SUBSTEPS)).tolist()
        # Exact mean wheel speed over the sample from the wheel angle change.
        qpos = self._v_qpos.tolist()
        qw = [qpos[i] for i in self._wheel_qpos]
        prev = self._prev_qw
        self._omega = [(qw[i] - prev[i]) / SAMPLE_PERIOD_S for i in range(4)]
        self._prev_qw = qw
        self._qpos = qpos
        counts = self._encoder_counts(qpos)
        q = 2.0 * math.pi / self.config.geometry.encoder_cpr / SAMPLE_PERIOD_S
        drop = as_floats(e.encoder_dropout)
        last = self._counts
        self._enc = [0.0 if drop[i] else (counts[i] - last[i]) * q for i in range(4)]
        self._counts = counts
        return a[0:3], a[3:6], volts

    def step(
        self, cmd_v: float, cmd_w: float, effects: Effects, out: np.ndarray | None = None
    ) -> np.ndarray:
        """Advance one 50 Hz sample under ``effects``; return the channel row.

        Parameters
        ----------
        cmd_v, cmd_w : float
            Commanded forward speed (m/s) and yaw rate (rad/s).
        effects : Effects
            The hooks faults act through (neutral for a nominal sample).
        out : ndarray, optional
            A (len(CHANNELS),) float64 array to write the row into.
        """
        cfg = self.config
        # The commands of the last seconds, for a command delay (the driver reads the
        # one sent that many samples ago; cmd.* records what was sent now).
        hist = self._cmd_history
        hist.append((float(cmd_v), float(cmd_w)))
        lag = int(effects.command_delay_samples)
        drive_v, drive_w = hist[max(0, len(hist) - 1 - lag)] if lag > 0 else (cmd_v, cmd_w)
        accel, gyro, volts = self._physics_step(drive_v, drive_w, effects)
        n = self._noise.next()
        omega = self._omega
        k_now, r_now = self._k_now, self._r_now
        row: list[float] = []
        p_drive = 0.0
        eta = cfg.battery.driver_efficiency
        amb = cfg.ambient_temp_c
        mp = cfg.motor
        opened = as_floats(effects.motor_open)
        tscale = as_floats(effects.motor_torque_scale)
        for i in range(4):
            cur = (volts[i] - k_now[i] * omega[i]) / r_now[i]
            if opened[i]:
                cur = 0.0
            elif tscale[i] < 1.0:
                lim = tscale[i] * mp.current_limit
                cur = min(max(cur, -lim), lim)
            p_el = volts[i] * cur
            p_drive += p_el / eta if p_el > 0.0 else p_el * eta
            temp = self.motor_temp[i]
            temp += (
                SAMPLE_PERIOD_S
                * (cur * cur * r_now[i] - (temp - amb) / mp.thermal_resistance)
                / (mp.thermal_capacity)
            )
            self.motor_temp[i] = temp
            row += [
                self._enc[i],
                cur + 0.05 * n[i],
                volts[i],
                k_now[i] * cur,
                temp + 0.05 * n[4 + i],
            ]
        bat = self.battery
        g_par = float(effects.parasitic_conductance)
        r_bat = float(effects.battery_resistance_scale)
        if not (g_par >= 0.0 and r_bat > 0.05):
            if not g_par >= 0.0:
                _bad("parasitic_conductance", None, g_par, ">= 0")
            _bad("battery_resistance_scale", None, r_bat, "> 0.05")
        bat.step(
            p_drive + cfg.battery.electronics_w,
            g_par,
            r_bat,
            amb,
            SAMPLE_PERIOD_S,
        )
        bv = bat.voltage + 0.01 * n[8]
        bi = bat.current + 0.05 * n[9]
        row += [bv, bi, bat.soc, bv * bi, bat.temp + 0.05 * n[10]]
        sd = self._v_sensordata.tolist()
        qa = self._s_quat
        row += self.imu.sample(
            accel, gyro, sd[qa : qa + 4], effects.imu_accel_bias, effects.imu_gyro_bias
        )
        gp, gv = self._s_gpos, self._s_gvel
        row += self.gnss.sample(
            sd[gp : gp + 3],
            sd[gv : gv + 3],
            float(effects.gnss_cn0_suppression_db),
            effects.gnss_offset_enu,
            sd[qa : qa + 4],
        )
        enc = self._enc
        r0 = cfg.geometry.wheel_radius
        left = 0.5 * (enc[0] + enc[2])
        right = 0.5 * (enc[1] + enc[3])
        row += [
            float(cmd_v),
            float(cmd_w),
            r0 * 0.5 * (left + right),
            r0 * (right - left) / cfg.geometry.track_eff,
        ]
        if effects.sensor:
            # What the channels read; the controller above saw the true values.
            self._sensor_state.previous = self._prev_row
            self._prev_row = list(row)
            apply_sensors(row, effects.sensor, self._sensor_state, cfg.geometry)
        else:
            self._prev_row = row
        self.cmd = (float(cmd_v), float(cmd_w))
        self.k += 1
        self.t = self.k * SAMPLE_PERIOD_S
        if out is None:
            return np.array(row, dtype=np.float64)
        out[:] = row
        return out

    # ------------------------------------------------------------------ queries
    @staticmethod
    def row_names() -> tuple[str, ...]:
        """Channel names of a row, in order (``faultbed.sim.channels.CHANNELS``)."""
        return tuple(c.name for c in CHANNELS)

    def pose(self) -> tuple[float, float, float]:
        """True planar pose (east, north, yaw) of the chassis."""
        q = self._qpos  # refreshed after every sample's substeps
        w, x, y, z = q[3], q[4], q[5], q[6]
        return q[0], q[1], math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))

    def speed(self) -> float:
        """True horizontal speed of the chassis (m/s)."""
        v = self.d.qvel
        return math.hypot(float(v[0]), float(v[1]))

    def robot_parameters(self) -> dict:
        """Physical parameters for the recording's metadata."""
        cfg = self.config
        return {
            "geometry": cfg.geometry.as_dict(),
            "mass_without_payload_kg": cfg.geometry.chassis_mass + 4 * cfg.geometry.wheel_mass,
            "payload_kg": cfg.payload_kg,
            "rolling_resistance": cfg.rolling_resistance,
            "motor": cfg.motor.as_dict(),
            "battery": cfg.battery.as_dict(),
            "imu": cfg.imu.as_dict(),
            "gnss": cfg.gnss.as_dict(),
            "timestep_s": float(self.m.opt.timestep),
            "substeps": SUBSTEPS,
        }


CHANNEL_COUNT = len(CHANNELS)


def _bad(field: str, index: int | None, value: float, expected: str) -> None:
    where = field if index is None else f"{field}[{index}]"
    raise ValueError(f"effects.{where}: expected {expected}, got {value!r}")
