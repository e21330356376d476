"""Nominal missions: determinism, time base, finite channels, labels, physics sanity."""

from __future__ import annotations

import numpy as np
import pytest
from faultbed.scenarios.mission import (
    MISSION_STREAMS,
    MissionRun,
    MissionSpec,
    mission_streams,
    sim_speed,
    simulate,
)
from faultbed.scenarios.pedestrians import Pedestrians
from faultbed.sim.channels import CHANNELS
from faultbed.sim.terrain import Terrain


@pytest.fixture(scope="module")
def nominal():
    return simulate(MissionSpec(duration_s=45.0), 11)


@pytest.mark.exact
def test_same_seed_same_bytes_other_seed_other_mission(nominal):
    again = simulate(MissionSpec(duration_s=45.0), 11)
    assert again.data.tobytes() == nominal.data.tobytes()
    assert again.meta["waypoints"] == nominal.meta["waypoints"]
    other = simulate(MissionSpec(duration_s=45.0), 12)
    assert other.meta["waypoints"]["points"] != nominal.meta["waypoints"]["points"]
    assert not np.array_equal(other.channel("battery.current"), nominal.channel("battery.current"))


def test_exact_50hz_time_base_and_channel_order(nominal):
    n = 45 * 50
    assert nominal.t.dtype == np.float64 and nominal.t.shape == (n,)
    assert np.array_equal(nominal.t, np.arange(n) / 50.0)
    np.testing.assert_allclose(np.diff(nominal.t), 0.02, rtol=0, atol=1e-12)
    assert list(nominal.channels) == [c.name for c in CHANNELS]
    assert [c["name"] for c in nominal.meta["channels"]] == list(nominal.channels)


def test_channels_finite_except_documented_gnss_gaps(nominal):
    for spec in CHANNELS:
        x = nominal.channel(spec.name)
        if spec.may_be_nan:
            no_fix = nominal.channel("gnss.fix") == 0
            assert np.array_equal(np.isnan(x), no_fix), spec.name
        else:
            assert np.isfinite(x).all(), spec.name


def test_nominal_labels_are_zero(nominal):
    assert nominal.label.dtype == np.int8 and not nominal.label.any()
    assert set(nominal.fault) == {""} and nominal.meta["faults"] == []


def test_robot_reaches_its_waypoints_and_soc_falls(nominal):
    wp = nominal.meta["waypoints"]
    assert wp["total"] >= 2 and wp["reached"] == wp["total"]
    soc = nominal.channel("battery.soc")
    assert soc[-1] < soc[0] and np.all(np.diff(soc) < 1e-6)
    # The robot ends near its last waypoint (GNSS error a few metres).
    east, north = nominal.channel("gnss.east")[-1], nominal.channel("gnss.north")[-1]
    last = wp["points"][-1]
    assert np.hypot(east - last[0], north - last[1]) < 8.0


def test_given_waypoints_are_followed():
    spec = MissionSpec(
        duration_s=30.0, waypoints=[[8.0, 0.0], [8.0, 8.0]], pedestrian_rate_per_min=0.0
    )
    rec = simulate(spec, 2)
    assert rec.meta["waypoints"]["reached"] == 2 and rec.meta["waypoints"]["total"] == 2


def test_odometry_agrees_with_gnss_speed_on_flat_ground():
    spec = MissionSpec(
        duration_s=40.0, terrain_slope_deg=0.0, terrain_bumps=0, pedestrian_rate_per_min=0.0
    )
    rec = simulate(spec, 3)
    assert rec.meta["start"]["flat"]
    ov, gs = rec.channel("odom.v"), rec.channel("gnss.speed")
    straight = (np.abs(rec.channel("cmd.w")) < 0.05) & (ov > 0.5)
    assert straight.sum() > 500
    assert abs(ov[straight].mean() - gs[straight].mean()) < 0.05
    assert np.mean(np.abs(ov[straight] - gs[straight])) < 0.1


def test_pedestrians_stop_the_robot():
    spec = MissionSpec(duration_s=40.0, pedestrian_rate_per_min=20.0)
    # The first seed whose encounters include both kinds (drawn from its own stream).
    seed = next(
        s
        for s in range(50)
        if {
            e.kind
            for e in Pedestrians.generate(mission_streams(s)["pedestrians"], 20.0, 40.0).encounters
        }
        == {"stop", "swerve"}
    )
    rec = simulate(spec, seed)
    kinds = {p["kind"] for p in rec.meta["pedestrians"]}
    assert kinds == {"stop", "swerve"}
    cmd_v = rec.channel("cmd.v")
    for p in rec.meta["pedestrians"]:
        k = int((p["start"] + p["duration"] - 0.2) * 50)
        if p["kind"] == "stop" and k < rec.n_samples:
            assert cmd_v[k] < 0.05  # held still at the end of the stop


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("duration_s", -1.0),
        ("payload_kg", [5.0, 1.0]),
        ("waypoints", [[1.0]]),
        ("cruise_speed", "fast"),
        ("terrain_bumps", 2.5),
    ],
)
def test_bad_mission_fields_are_named(field, value):
    with pytest.raises(ValueError, match=rf"mission\.{field}"):
        MissionSpec.from_dict({field: value})


def test_unknown_field_and_bad_seed_are_refused():
    with pytest.raises(ValueError, match=r"mission.colour"):
        MissionSpec.from_dict({"colour": "red"})
    with pytest.raises(ValueError, match=r"seed"):
        simulate(MissionSpec(duration_s=1.0), -3)


def test_mission_round_trips_through_a_dict():
    spec = MissionSpec(duration_s=12.5, waypoints=[[1.0, 2.0]], payload_kg=[1.0, 2.0])
    assert MissionSpec.from_dict(spec.to_dict()) == spec


def test_sim_speed_reports_its_measurement():
    r = sim_speed(2.0, seed=1)
    assert r["samples"] == 100.0
    assert r["realtime_factor"] == pytest.approx(2.0 / (r["build_s"] + r["loop_s"]), rel=1e-6)


@pytest.mark.slow
def test_ten_minute_mission_stays_physical():
    rec = simulate(MissionSpec(duration_s=600.0), 21)
    wp = rec.meta["waypoints"]
    assert wp["reached"] == wp["total"] >= 10
    nan_ok = [c.may_be_nan for c in CHANNELS]
    assert np.isfinite(rec.data[:, [not x for x in nan_ok]]).all()
    soc = rec.channel("battery.soc")
    assert 0.005 < soc[0] - soc[-1] < 0.1  # tens of watts for ten minutes on 520 Wh
    assert rec.channel("wheel.fl.temp").max() < 60.0


def test_streams_are_spawned_once_in_the_recorded_order():
    # A child's numbers depend on its spawn index: this order is part of every recording.
    children = np.random.SeedSequence(11).spawn(7)
    streams = mission_streams(11)
    assert tuple(streams) == MISSION_STREAMS
    for i, name in enumerate(MISSION_STREAMS):
        expected = np.random.default_rng(children[i]).random(3)
        assert np.array_equal(streams[name].random(3), expected), name
    # the simulator gets the mission's own terrain / sensor streams, not a second spawn
    run = MissionRun(MissionSpec(duration_s=1.0, terrain_size_m=40.0), 11)
    fresh = mission_streams(11)
    assert np.array_equal(
        run.sim.terrain.heights, Terrain.generate(run.config.terrain, fresh["terrain"]).heights
    )
