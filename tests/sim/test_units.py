"""Small units: Effects, channels, battery, GNSS tables, terrain, env spec."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from faultbed.sim.battery import Battery, BatteryParams
from faultbed.sim.channels import CHANNELS
from faultbed.sim.effects import Effects
from faultbed.sim.gnss import GnssParams, Sky, fix_for, hdop_from_geometry
from faultbed.sim.terrain import Terrain, TerrainParams

CONTRACT_NAMES = (
    [
        f"wheel.{w}.{q}"
        for w in ("fl", "fr", "rl", "rr")
        for q in ("speed", "current", "voltage", "torque", "temp")
    ]
    + [f"battery.{q}" for q in ("voltage", "current", "soc", "power", "temp")]
    + [f"imu.accel.{a}" for a in "xyz"]
    + [f"imu.gyro.{a}" for a in "xyz"]
    + [f"imu.orient.{a}" for a in ("roll", "pitch", "yaw")]
    + [
        f"gnss.{q}"
        for q in ("east", "north", "up", "speed", "course", "fix", "sats", "hdop", "cn0")
    ]
    + ["cmd.v", "cmd.w", "odom.v", "odom.w"]
)


def test_channels_cover_design_names_with_units():
    names = [c.name for c in CHANNELS]
    assert set(CONTRACT_NAMES) <= set(names) and len(names) == len(set(names)) >= 40
    assert all(c.unit and c.description for c in CHANNELS)
    nan_ok = {c.name for c in CHANNELS if c.may_be_nan}
    assert nan_ok == {
        "gnss.east",
        "gnss.north",
        "gnss.up",
        "gnss.speed",
        "gnss.course",
        "gnss.hdop",
        "gnss.cn0",
    }
    # Every channel that may be NaN says when; no other channel does.
    assert all(bool(c.nan_when) == c.may_be_nan for c in CHANNELS)


def test_effects_reset_is_in_place_and_spares_caller_arrays():
    e = Effects()
    arr = e.motor_kt_scale
    mine = np.array([1.0, 2.0, 3.0])
    e.gnss_offset_enu = mine
    e.motor_kt_scale[0] = 0.3
    e.parasitic_conductance = 0.1
    e.frozen_channels.add("cmd.v")
    e.reset()
    assert e.is_neutral() and e.motor_kt_scale is arr
    assert mine.tolist() == [1.0, 2.0, 3.0]


def test_battery_sags_and_discharges_by_coulomb_counting():
    b = Battery(BatteryParams(), 0.8, 20.0)
    v0 = b.voltage
    for _ in range(500):  # 10 s at 500 W
        b.step(500.0, 0.0, 1.0, 20.0, 0.02)
    assert b.voltage < v0 - 500 / v0 * 0.06 * 0.9
    assert b.soc == pytest.approx(0.8 - b.current * 10 / 3600 / 20, rel=0.05)
    # Parasitic conductance alone draws V * G.
    c = Battery(BatteryParams(), 0.8, 20.0)
    c.step(0.0, 0.5, 1.0, 20.0, 0.02)
    assert c.current == pytest.approx(0.5 * c.voltage, rel=1e-9)


def _los(el_deg, az_deg):
    el, az = np.radians(el_deg), np.radians(az_deg)
    return np.c_[np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)]


def test_hdop_follows_the_geometry_of_the_used_satellites():
    assert [fix_for(n) for n in (12, 5, 4, 3, 2, 0)] == [3, 3, 2, 2, 0, 0]
    # Four evenly round the horizon and one overhead: G^T G is diagonal, so the
    # east and north variances are 1 / (sum of cos^2 el sin^2 az) = 1 / 2 each.
    ring = _los([0.0] * 4 + [90.0], [0.0, 90.0, 180.0, 270.0, 0.0])
    assert hdop_from_geometry(ring) == pytest.approx(1.0)
    # The same count clustered in one part of the sky dilutes far more.
    clustered = _los([60.0, 65.0, 70.0, 75.0, 80.0], [0.0, 10.0, 20.0, 30.0, 40.0])
    assert hdop_from_geometry(clustered) > 5 * hdop_from_geometry(ring)
    # More satellites spread evenly: HDOP falls.
    rng = np.random.default_rng(0)
    hd = []
    for n in (6, 12, 24):
        el = np.degrees(np.arcsin(rng.uniform(0.1, 1.0, n)))
        hd.append(hdop_from_geometry(_los(el, rng.uniform(0, 360, n))))
    assert all(a > b for a, b in itertools.pairwise(hd))
    # Too few satellites, or all in one vertical plane (singular): undefined, NaN.
    assert np.isnan(hdop_from_geometry(ring[:3]))
    assert np.isnan(hdop_from_geometry(_los([10.0, 30.0, 50.0, 70.0], [45.0] * 4)))
    # A 2-D solution (height held) needs one satellite fewer.
    assert np.isfinite(hdop_from_geometry(ring[:3], solve_height=False))


def test_sky_moves_satellites_rise_and_set_and_obstacles_occlude():
    p = GnssParams()
    sky = Sky(np.random.default_rng(5), p, 60.0)
    again = Sky(np.random.default_rng(5), p, 60.0)
    assert np.array_equal(sky.directions(123.0), again.directions(123.0))
    mask = np.sin(np.radians(p.elevation_mask_deg))
    up = np.array([sky.directions(t)[:, 2] >= mask for t in np.arange(0.0, 7200.0, 60.0)])
    assert up.sum(axis=1).min() >= 12  # about half the sphere in view at any time
    rose = (~up[0] & up[-1]).any()
    set_ = (up[0] & ~up[-1]).any()
    assert rose and set_  # over two hours some rise and some set
    # Obstacles stand outside the terrain square, so the robot never is in one.
    assert (np.abs(sky.obstacles[:, :2]).max(axis=1) > 60.0 + sky.obstacles[:, 2]).all()
    # Where the robot stands and where it points change which satellites it sees.
    u = sky.directions(0.0)
    free = Sky(np.random.default_rng(5), GnssParams(obstacles=0, body_mask_deg=0.0), 60.0)
    open_sky = free.line_of_sight(u, 0.0, 0.0, 0.0)
    assert np.array_equal(open_sky, u[:, 2] >= mask)
    seen = {
        tuple(sky.line_of_sight(u, x, y, yaw))
        for x in (-50.0, 0.0, 50.0)
        for y in (-50.0, 0.0, 50.0)
        for yaw in (0.0, 2.0, 4.0)
    }
    assert len(seen) > 3
    for s in seen:
        assert not (np.array(s) & ~open_sky).any()  # occlusion only ever hides


def test_terrain_is_seeded_and_respects_its_slope():
    p = TerrainParams(size_m=60, slope_deg=5.0, bumps=0, friction_patches=4)
    a = Terrain.generate(p, np.random.default_rng(1))
    b = Terrain.generate(p, np.random.default_rng(1))
    c = Terrain.generate(p, np.random.default_rng(2))
    assert np.array_equal(a.heights, b.heights) and not np.array_equal(a.heights, c.heights)
    gy, gx = np.gradient(a.heights, 0.2)
    assert np.degrees(np.arctan(np.hypot(gx, gy).max())) == pytest.approx(5.0, abs=0.1)
    assert a.height(0.0, 0.0) == pytest.approx(0.0, abs=1e-12)
    assert set(np.unique(a.friction_grid)) - {p.base_friction}  # some patches


def test_model_elements_are_named_and_accessors_follow_runtime_changes():
    import mujoco
    from faultbed.sim.simulator import SimConfig, SimStreams, Simulator

    sim = Simulator(
        SimConfig(
            terrain=TerrainParams(size_m=30, slope_deg=0, bumps=0), flat=True, payload_kg=10.0
        ),
        SimStreams.from_seed(0),
    )
    m = sim.physics.model.ptr
    for kind, count in (
        (mujoco.mjtObj.mjOBJ_BODY, m.nbody),
        (mujoco.mjtObj.mjOBJ_JOINT, m.njnt),
        (mujoco.mjtObj.mjOBJ_ACTUATOR, m.nu),
        (mujoco.mjtObj.mjOBJ_SITE, m.nsite),
        (mujoco.mjtObj.mjOBJ_SENSOR, m.nsensor),
    ):
        start = 1 if kind == mujoco.mjtObj.mjOBJ_BODY else 0  # body 0 is the world
        for i in range(start, count):
            assert mujoco.mj_id2name(m, kind, i), (kind, i)
    assert sim.physics.total_mass() == pytest.approx(48.0 + 10.0)
    e = Effects()
    e.payload_extra_kg = 7.5
    sim.step(0.0, 0.0, e)
    assert sim.physics.payload_mass() == pytest.approx(17.5)
    assert sim.physics.total_mass() == pytest.approx(48.0 + 17.5)
    e.reset()
    sim.step(0.0, 0.0, e)
    assert sim.physics.payload_mass() == pytest.approx(10.0)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("wheel_radius_scale", -1.0),
        ("bearing_drag", -0.1),
        ("motor_kt_scale", 0.0),
        ("motor_resistance_scale", 0.0),
        ("wheel_friction_scale", float("nan")),
    ],
)
def test_out_of_range_wheel_effects_are_named(field, value):
    from faultbed.sim.simulator import SimConfig, SimStreams, Simulator

    sim = Simulator(
        SimConfig(terrain=TerrainParams(size_m=30, slope_deg=0, bumps=0), flat=True),
        SimStreams.from_seed(0),
    )
    e = Effects()
    getattr(e, field)[2] = value
    with pytest.raises(ValueError, match=rf"effects\.{field}\[2\]"):
        sim.step(0.0, 0.0, e)


def test_out_of_range_battery_effects_are_named():
    from faultbed.sim.simulator import SimConfig, SimStreams, Simulator

    sim = Simulator(
        SimConfig(terrain=TerrainParams(size_m=30, slope_deg=0, bumps=0), flat=True),
        SimStreams.from_seed(0),
    )
    for field, value in (("parasitic_conductance", -1.0), ("battery_resistance_scale", 0.0)):
        e = Effects()
        setattr(e, field, value)
        with pytest.raises(ValueError, match=rf"effects\.{field}"):
            sim.step(0.0, 0.0, e)


def test_simulator_takes_its_streams_not_a_seed():
    from faultbed.sim.simulator import SimConfig, SimStreams, Simulator

    cfg = SimConfig(terrain=TerrainParams(size_m=30, slope_deg=0, bumps=0), flat=True)
    with pytest.raises(ValueError, match=r"streams: expected SimStreams"):
        Simulator(cfg, 3)
    a, b = SimStreams.from_seed(3), SimStreams.from_seed(3)
    assert [g.random() for g in vars(a).values()] == [g.random() for g in vars(b).values()]
    draws = [g.random() for g in vars(SimStreams.from_seed(3)).values()]
    assert len(set(draws)) == 4  # independent children, one per concern
