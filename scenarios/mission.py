"""A nominal navigation mission, and running it (with faults) into a recording.

:class:`MissionSpec` holds plain values (all parseable from TOML); :func:`simulate`
builds the terrain, route, pedestrians and robot from the seed, steps the simulator
at 50 Hz while the faults write into an :class:`~sim.effects.Effects`, and returns a
:class:`~scenarios.recording.Recording`.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from faultbed.scenarios.recording import Recording, package_version, time_base
from faultbed.scenarios.recording_schema import FORMAT_NAME, FORMAT_VERSION
from faultbed.scenarios.schedule import Fault, FaultSchedule, label_of

from faultbed.checks import check_int, is_finite_number
from faultbed.clock import SAMPLE_PERIOD_S, SAMPLE_RATE_HZ

# The mission's random streams, spawned once from SeedSequence(seed) in this order: a
# child's numbers depend on its index, so the order is part of every recording.
MISSION_STREAMS: tuple[str, ...] = (
    "route",
    "terrain",
    "pedestrians",
    "start",
    "imu",
    "gnss",
    "motor",
)

# Bounds on every count of a mission: far above any real mission, far below what
# would exhaust memory (a 1e9-leg route draws 256 GB of random numbers).
MAX_ROUTE_LEGS = 10_000
MAX_WAYPOINTS = 10_000
MAX_BUMPS = 10_000
MAX_FRICTION_PATCHES = 500
MAX_DURATION_S = 24 * 3600.0


@dataclass
class MissionSpec:
    """A nominal delivery mission in a public place; every field a plain TOML value.

    Attributes
    ----------
    duration_s : float
        Mission length in seconds (> 0); the recording has ``round(50 * duration_s)``
        samples.
    waypoints : list of [east, north] or None
        Waypoints in metres from the start point (1 to 10,000 of them, finite); None
        draws a route from the seed.
    route_legs : int or None
        Number of legs of a generated route (1 to 10,000); None sizes it so the route
        takes about 90 % of the mission at the cruise speed.
    route_leg_m : [min, max]
        Range of a generated leg's length (m).
    route_turn_deg : float
        Largest heading change between two generated legs (degrees).
    cruise_speed : float
        Forward speed the robot cruises at (m/s).
    max_yaw_rate : float
        Largest commanded yaw rate (rad/s).
    waypoint_tolerance_m : float
        Distance at which a waypoint counts as reached (m).
    terrain_size_m : float
        Side of the square terrain around the start point (m); the route stays inside.
    terrain_slope_deg : float
        Steepest grade of the smooth hills (degrees); 0 gives flat ground.
    terrain_bumps : int
        Number of small bumps (kerbs, roots, speed bumps) on the terrain (0 to 10,000).
    terrain_bump_height_m : float
        Largest bump height (m).
    terrain_friction_patches : int
        Number of low-friction patches (wet grass, gravel), 0 to 500.
    terrain_friction : [min, max]
        Range of a patch's friction coefficient; the rest of the ground has
        ``terrain_base_friction``.
    terrain_base_friction : float
        Friction coefficient of the ordinary ground (paving).
    terrain_grade_deg : float
        A constant grade rising toward east (degrees) on top of the hills; 0 for none.
    pedestrian_rate_per_min : float
        Mean rate of pedestrian encounters (Poisson); each makes the robot stop or
        swerve for a few seconds.
    payload_kg : [min, max]
        Range of the nominal payload, drawn uniformly per mission (kg).
    battery_soc : [min, max]
        Range of the starting state of charge, drawn uniformly per mission (0..1).
    ambient_temp_c : float
        Ambient temperature (°C): start temperature of motors and battery.
    battery_resistance_scale : float
        Nominal ageing of the pack: its internal resistance times this (1 to 3). A
        condition of the mission, not a fault: the label stays 0 and the fault-free
        twin holds it too (a stream's slow drift, docs/scenario-format.md).
    tyre_radius_scale : float
        Nominal tread wear: every tyre's rolling radius times this (0.9 to 1), a
        condition like ``battery_resistance_scale``.

    Examples
    --------
    >>> MissionSpec(duration_s=20).n_samples
    1000
    >>> MissionSpec.from_dict({"duration_s": 30, "payload_kg": [5, 10]}).payload_kg
    [5.0, 10.0]
    """

    duration_s: float = 60.0
    waypoints: list[list[float]] | None = None
    route_legs: int | None = None
    route_leg_m: list[float] = field(default_factory=lambda: [8.0, 25.0])
    route_turn_deg: float = 100.0
    cruise_speed: float = 1.2
    max_yaw_rate: float = 1.0
    waypoint_tolerance_m: float = 1.0
    terrain_size_m: float = 120.0
    terrain_slope_deg: float = 4.0
    terrain_bumps: int = 60
    terrain_bump_height_m: float = 0.03
    terrain_friction_patches: int = 6
    terrain_friction: list[float] = field(default_factory=lambda: [0.45, 0.75])
    terrain_base_friction: float = 0.95
    terrain_grade_deg: float = 0.0
    pedestrian_rate_per_min: float = 1.0
    payload_kg: list[float] = field(default_factory=lambda: [0.0, 20.0])
    battery_soc: list[float] = field(default_factory=lambda: [0.6, 1.0])
    ambient_temp_c: float = 20.0
    battery_resistance_scale: float = 1.0
    tyre_radius_scale: float = 1.0

    def __post_init__(self) -> None:
        self.validate()

    @property
    def n_samples(self) -> int:
        """Number of 50 Hz samples of the mission."""
        return round(self.duration_s * SAMPLE_RATE_HZ)

    def validate(self, source: str = "mission") -> None:
        """Check every field; ValueError naming ``source.field`` and what was expected."""

        def bad(name: str, expected: str) -> None:
            value = getattr(self, name)
            raise ValueError(f"{source}.{name}: expected {expected}, got {value!r}")

        def number(name: str, lo: float | None = None, hi: float | None = None) -> float:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                bad(name, "a finite number")
            if (lo is not None and v < lo) or (hi is not None and v > hi):
                bad(name, f"a number in [{lo}, {hi}]")
            setattr(self, name, float(v))
            return float(v)

        def integer(name: str, lo: int, hi: int) -> None:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                bad(name, f"an integer in [{lo}, {hi}]")

        def pair(name: str, lo: float, hi: float) -> None:
            v = getattr(self, name)
            ok = isinstance(v, list | tuple) and len(v) == 2 and all(is_finite_number(x) for x in v)
            if not ok or not (lo <= v[0] <= v[1] <= hi):
                bad(name, f"[min, max] with {lo} <= min <= max <= {hi}")
            setattr(self, name, [float(v[0]), float(v[1])])

        number("duration_s", SAMPLE_PERIOD_S, MAX_DURATION_S)
        number("cruise_speed", 0.1, 2.5)
        number("max_yaw_rate", 0.1, 3.0)
        number("waypoint_tolerance_m", 0.2, 10.0)
        number("terrain_size_m", 20.0, 400.0)
        number("terrain_slope_deg", 0.0, 15.0)
        number("terrain_bump_height_m", 0.0, 0.08)
        number("terrain_base_friction", 0.2, 2.0)
        number("terrain_grade_deg", -10.0, 10.0)
        number("pedestrian_rate_per_min", 0.0, 30.0)
        number("ambient_temp_c", -30.0, 50.0)
        number("battery_resistance_scale", 1.0, 3.0)
        number("tyre_radius_scale", 0.9, 1.0)
        number("route_turn_deg", 0.0, 180.0)
        integer("terrain_bumps", 0, MAX_BUMPS)
        integer("terrain_friction_patches", 0, MAX_FRICTION_PATCHES)
        pair("route_leg_m", 1.0, 200.0)
        pair("terrain_friction", 0.1, 2.0)
        pair("payload_kg", 0.0, 40.0)
        pair("battery_soc", 0.05, 1.0)
        if self.route_legs is not None:
            integer("route_legs", 1, MAX_ROUTE_LEGS)
        if self.waypoints is not None:
            wp = self.waypoints
            half = self.terrain_size_m / 2 - 5.0
            ok = isinstance(wp, list | tuple) and 1 <= len(wp) <= MAX_WAYPOINTS
            ok = ok and all(
                isinstance(p, list | tuple) and len(p) == 2 and all(is_finite_number(x) for x in p)
                for p in wp
            )
            if not ok:
                bad(
                    "waypoints",
                    f"a list of 1 to {MAX_WAYPOINTS} [east, north] pairs of finite numbers",
                )
            if any(abs(x) > half for p in wp for x in p):
                bad("waypoints", f"points within +-{half:g} m of the start (terrain_size_m)")
            self.waypoints = [[float(p[0]), float(p[1])] for p in wp]

    @classmethod
    def from_dict(cls, values: Mapping[str, Any], source: str = "mission") -> MissionSpec:
        """Build from a TOML table; unknown keys and bad values name ``source.field``."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(
                f"{source}.{unknown[0]}: unknown mission field (known: {', '.join(sorted(known))})"
            )
        spec = cls.__new__(cls)
        for f in dataclasses.fields(cls):
            if f.name in values:
                setattr(spec, f.name, values[f.name])
            elif f.default is not dataclasses.MISSING:
                setattr(spec, f.name, f.default)
            else:
                setattr(spec, f.name, f.default_factory())  # type: ignore[misc]
        spec.validate(source)
        return spec

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (TOML/JSON-ready) of every field."""
        return dataclasses.asdict(self)


class MissionRun:
    """A mission set up from its seed: simulator, follower and pedestrians.

    :func:`simulate` drives it; it is public so that benchmarks and interactive use
    can step a mission themselves.
    """

    def __init__(self, mission: MissionSpec, seed: int):
        from faultbed.scenarios.pedestrians import Pedestrians
        from faultbed.scenarios.routes import generate_route
        from faultbed.sim.controller import WaypointFollower
        from faultbed.sim.simulator import SimConfig, SimStreams, Simulator
        from faultbed.sim.terrain import TerrainParams

        self.mission = mission
        self.seed = seed = check_int("seed", seed, 0)
        streams = mission_streams(seed)
        if mission.waypoints is None:
            self.waypoints, start_yaw = generate_route(
                streams["route"],
                mission.duration_s,
                mission.cruise_speed,
                mission.route_leg_m,
                mission.route_turn_deg,
                mission.terrain_size_m,
                mission.route_legs,
            )
        else:
            self.waypoints = [list(p) for p in mission.waypoints]
            e, n = self.waypoints[0]
            start_yaw = math.atan2(n, e) if (e or n) else 0.0
        u_payload, u_soc = streams["start"].uniform(size=2)
        lo, hi = mission.payload_kg
        self.payload_kg = float(lo + (hi - lo) * u_payload)
        lo, hi = mission.battery_soc
        self.battery_soc = float(lo + (hi - lo) * u_soc)
        self.pedestrians = Pedestrians.generate(
            streams["pedestrians"], mission.pedestrian_rate_per_min, mission.duration_s
        )
        terrain = TerrainParams(
            size_m=mission.terrain_size_m,
            slope_deg=mission.terrain_slope_deg,
            bumps=mission.terrain_bumps,
            bump_height_m=mission.terrain_bump_height_m,
            friction_patches=mission.terrain_friction_patches,
            friction_range=tuple(mission.terrain_friction),
            base_friction=mission.terrain_base_friction,
            grade_deg=mission.terrain_grade_deg,
        )
        flat = (
            mission.terrain_slope_deg == 0.0
            and mission.terrain_grade_deg == 0.0
            and (mission.terrain_bumps == 0 or mission.terrain_bump_height_m == 0.0)
        )
        self.config = SimConfig(
            terrain=terrain,
            payload_kg=self.payload_kg,
            battery_soc=self.battery_soc,
            ambient_temp_c=mission.ambient_temp_c,
            start_yaw=start_yaw,
            flat=flat,
        )
        self.start_yaw = start_yaw
        self.sim = Simulator(
            self.config,
            SimStreams(
                terrain=streams["terrain"],
                imu=streams["imu"],
                gnss=streams["gnss"],
                motor=streams["motor"],
            ),
        )
        self.follower = WaypointFollower(
            self.waypoints,
            cruise_speed=mission.cruise_speed,
            max_yaw_rate=mission.max_yaw_rate,
            tolerance=mission.waypoint_tolerance_m,
        )
        # Nominal wear, multiplied into the faults' effects for the physics step only:
        # the label stays 0 and a twin (no faults) holds the same wear.
        self._wear = (mission.battery_resistance_scale, mission.tyre_radius_scale)
        self._worn = self._wear != (1.0, 1.0)

    def command(self) -> tuple[float, float]:
        """The follower's (v, w) for the robot's state now (pedestrians included)."""
        sim = self.sim
        x, y, yaw = sim.pose()
        factor, offset = self.pedestrians.modifiers(sim.t)
        return self.follower.command(x, y, yaw, factor, offset)

    def step(self, effects: Any, out: np.ndarray | None = None) -> np.ndarray:
        """One 50 Hz sample: follower command (with pedestrians), then the simulator.

        The row is the simulator's, before observation-only effects (frozen
        channels): :class:`~scenarios.schedule.FaultSchedule` applies those.
        """
        v, w = self.command()
        if not self._worn:
            return self.sim.step(v, w, effects, out)
        r, radius = effects.battery_resistance_scale, effects.wheel_radius_scale
        effects.battery_resistance_scale = r * self._wear[0]
        effects.wheel_radius_scale = np.asarray(radius, dtype=np.float64) * self._wear[1]
        try:
            return self.sim.step(v, w, effects, out)
        finally:
            effects.battery_resistance_scale, effects.wheel_radius_scale = r, radius

    def metadata(self) -> dict[str, Any]:
        """Mission-level metadata: start state, waypoints reached, pedestrians."""
        return {
            "robot": self.sim.robot_parameters(),
            "start": {
                "payload_kg": self.payload_kg,
                "battery_soc": self.battery_soc,
                "yaw": self.start_yaw,
                "flat": self.config.flat,
            },
            "waypoints": {
                "reached": self.follower.reached,
                "total": len(self.waypoints),
                "points": self.waypoints,
            },
            "pedestrians": [e.as_dict() for e in self.pedestrians.encounters],
        }


def simulate(
    mission: MissionSpec,
    seed: int,
    faults: Iterable[Fault] = (),
    progress: bool = False,
    scenario: dict | None = None,
) -> Recording:
    """Run one mission and return its recording.

    Each 50 Hz sample k at t_k = k / 50 goes through the
    :class:`~scenarios.schedule.FaultSchedule` of ``faults``: the active faults write
    their effects, the simulator steps, and ``label[k]`` / ``fault[k]`` record which
    faults were active.

    Parameters
    ----------
    mission : MissionSpec
        What to simulate.
    seed : int
        Seeds every random stream (route, terrain, pedestrians, start state, sensors).
    faults : iterable of Fault
        Objects following the fault protocol; none for a nominal mission.
    progress : bool
        Show a progress bar on stderr.
    scenario : dict, optional
        The scenario as given, embedded in the metadata (default: the mission).
    """
    from faultbed.sim.channels import CHANNELS

    faults = list(faults)
    run = MissionRun(mission, seed)
    schedule = FaultSchedule(faults)
    n = mission.n_samples
    t = time_base(n)
    data = np.empty((n, len(CHANNELS)), dtype=np.float64)
    label = np.zeros(n, dtype=np.int8)
    fault_col = [""] * n
    bar = None
    if progress:
        from tqdm.autonotebook import tqdm

        bar = tqdm(total=n, desc="simulate", leave=False, unit="sample")
    try:
        for k in range(n):
            _, active = schedule.sample(float(t[k]), run.step, data[k])
            if active:
                label[k], fault_col[k] = label_of(active)
            if bar is not None and k % 500 == 499:
                bar.update(500)
    except ValueError as exc:
        if str(exc).startswith("simulation diverged"):
            raise ValueError(f"{exc} (seed {run.seed})") from None
        raise
    finally:
        if bar is not None:
            bar.close()
    meta: dict[str, Any] = {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "seed": run.seed,
        "sample_rate_hz": SAMPLE_RATE_HZ,
        "package_version": package_version(),
        "duration_s": n / SAMPLE_RATE_HZ,
        "scenario": scenario if scenario is not None else {"mission": mission.to_dict()},
        "mission": mission.to_dict(),
        "channels": [c._asdict() for c in CHANNELS],
        "faults": [f.window() for f in faults],
    }
    meta.update(run.metadata())
    return Recording(t, data, [c.name for c in CHANNELS], label, fault_col, meta)


def mission_streams(seed: int) -> dict[str, np.random.Generator]:
    """The mission's generators by name (:data:`MISSION_STREAMS`), spawned once.

    Examples
    --------
    >>> a, b = mission_streams(3), mission_streams(3)
    >>> float(a["gnss"].normal()) == float(b["gnss"].normal())
    True
    >>> tuple(a) == MISSION_STREAMS
    True
    """
    children = np.random.SeedSequence(int(seed)).spawn(len(MISSION_STREAMS))
    return {
        name: np.random.default_rng(c) for name, c in zip(MISSION_STREAMS, children, strict=True)
    }


def sim_speed(duration_s: float = 600.0, seed: int = 0) -> dict[str, float]:
    """Time one nominal mission (default terrain) against real time.

    Returns a dict with ``duration_s``, ``samples``, ``build_s`` (terrain, model and
    route), ``loop_s`` (the 50 Hz loop), ``ms_per_sample`` and ``realtime_factor``
    (mission seconds per wall second, build included), and ``cpu_s`` /
    ``realtime_factor_cpu``, the same on this process's CPU time (less sensitive to
    other processes sharing the cores).

    Examples
    --------
    >>> r = sim_speed(1.0, seed=0)
    >>> r["samples"], r["realtime_factor"] > 0
    (50.0, True)
    """
    from faultbed.sim.effects import Effects

    mission = MissionSpec(duration_s=duration_s)
    c0 = time.process_time()
    t0 = time.perf_counter()
    run = MissionRun(mission, seed)
    t1 = time.perf_counter()
    effects = Effects()
    n = mission.n_samples
    out = np.empty(len(run.sim.row_names()))
    for _ in range(n):
        run.step(effects, out)
    t2 = time.perf_counter()
    cpu = time.process_time() - c0
    return {
        "duration_s": float(duration_s),
        "samples": float(n),
        "build_s": t1 - t0,
        "loop_s": t2 - t1,
        "ms_per_sample": 1000.0 * (t2 - t1) / n,
        "realtime_factor": duration_s / (t2 - t0),
        "cpu_s": cpu,
        "realtime_factor_cpu": duration_s / max(cpu, 1e-9),
    }
