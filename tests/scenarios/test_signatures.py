"""Each fault moves its physical signature the right way, by an amount that follows
from its parameters, against the same mission and seed without the fault (the twin).

One short, busy mission (a zig-zag route on flat ground, turns in place, no
pedestrians) serves every kind: each fault acts from ``START`` to the end, and the
statistics compare the faulty run with the twin over that window.
"""

from __future__ import annotations

import numpy as np
import pytest
from faultbed.scenarios import MissionSpec, make_fault, simulate
from faultbed.scenarios.faults import Intermittent, Ramp

WHEELS = ("fl", "fr", "rl", "rr")
START, END = 15.0, 40.0
SEED = 3
SPEC = MissionSpec(
    duration_s=END,
    terrain_slope_deg=0.0,
    terrain_bumps=0,
    terrain_friction_patches=0,
    pedestrian_rate_per_min=0.0,
    payload_kg=[10.0, 10.0],
    battery_soc=[0.8, 0.8],
    waypoints=[[8, 0], [8, 6], [16, 6], [16, 0], [24, 0], [24, 6]],
)


@pytest.fixture(scope="module")
def twin():
    return simulate(SPEC, SEED)


@pytest.fixture(scope="module")
def window(twin):
    return (twin.t >= START) & (twin.t < END)


def faulty(kind, target=None, profile=None, **parameters):
    f = make_fault(
        kind,
        start=START,
        duration=END - START,
        target=target,
        profile=profile,
        parameters=parameters,
    )
    return simulate(SPEC, SEED, [f]), f


def mean(rec, channel, w, fn=None):
    x = rec.channel(channel)[w]
    return float(np.mean(fn(x) if fn else x))


def abs_current(rec, wheel, w):
    return mean(rec, f"wheel.{wheel}.current", w, np.abs)


def test_power_drain_adds_v_over_r_to_battery_current(twin, window):
    r_ohm = 6.0
    rec, _ = faulty("power_drain", resistance_ohm=r_ohm)
    extra = rec.channel("battery.current")[window] - twin.channel("battery.current")[window]
    expected = rec.channel("battery.voltage")[window] / r_ohm
    assert extra.mean() == pytest.approx(expected.mean(), rel=0.05)
    extra_w = mean(rec, "battery.power", window) - mean(twin, "battery.power", window)
    v = mean(rec, "battery.voltage", window)
    assert extra_w == pytest.approx(v * v / r_ohm, rel=0.1)
    assert mean(rec, "battery.voltage", window) < mean(twin, "battery.voltage", window)
    # SoC falls faster: by the extra charge drawn, ~ V/R * time / capacity.
    soc_drop = twin.channel("battery.soc")[-1] - rec.channel("battery.soc")[-1]
    capacity_as = twin.meta["robot"]["battery"]["capacity_ah"] * 3600
    assert soc_drop == pytest.approx(extra.sum() * 0.02 / capacity_as, rel=0.05)


def test_overload_raises_motor_current_with_the_mass_ratio(twin, window):
    extra_kg = 35.0
    rec, _ = faulty("overload", mass_kg=extra_kg, com_offset_m=[0.1, 0.0, 0.05])
    robot = twin.meta["robot"]
    mass = robot["mass_without_payload_kg"] + robot["payload_kg"]
    ratio = (mass + extra_kg) / mass
    # Skid-steer turning torque follows the normal load, and current follows torque.
    cur_t = sum(abs_current(twin, w, window) for w in WHEELS)
    cur_f = sum(abs_current(rec, w, window) for w in WHEELS)
    assert cur_f / cur_t == pytest.approx(ratio, rel=0.2)
    assert mean(rec, "battery.power", window) > 1.3 * mean(twin, "battery.power", window)
    assert mean(rec, "battery.current", window) > mean(twin, "battery.current", window) + 1.0


def test_overload_forward_centre_of_mass_loads_the_front_wheels(twin, window):
    rec, _ = faulty("overload", mass_kg=35.0, com_offset_m=[0.2, 0.0, 0.0])

    def front_rear(r):
        front = abs_current(r, "fl", window) + abs_current(r, "fr", window)
        return front / (abs_current(r, "rl", window) + abs_current(r, "rr", window))

    # The front axle takes the load (and the turning scrub); the chassis pitches nose
    # down (positive pitch) on the tyres' compliance.
    assert front_rear(twin) == pytest.approx(1.0, abs=0.15)
    assert front_rear(rec) > 1.5
    pitch = mean(rec, "imu.orient.pitch", window) - mean(twin, "imu.orient.pitch", window)
    assert pitch > 0.01


def test_gnss_jamming_degrades_then_loses_the_fix(twin, window):
    # After the first GNSS update that sees the fault (5 Hz, 0.1 s latency).
    w = window & (twin.t >= START + 0.3)
    stats = {}
    for db in (10.0, 15.0, 40.0):
        rec, _ = faulty("gnss_jamming", suppression_db=db)
        fix = rec.channel("gnss.fix")[w]
        stats[db] = rec, fix
    rec15, fix15 = stats[15.0]
    drop = mean(twin, "gnss.cn0", w) - mean(rec15, "gnss.cn0", w)
    assert drop == pytest.approx(15.0, abs=0.5)  # all satellites above the floor
    assert mean(rec15, "gnss.sats", w) < mean(twin, "gnss.sats", w) - 5
    assert mean(rec15, "gnss.hdop", w) > 1.3 * mean(twin, "gnss.hdop", w)
    assert (fix15 > 0).all()  # degraded, not lost
    # Position error grows with suppression: the error process is shared with the
    # twin and scaled by HDOP, so the departure from the twin's fix grows with it.
    dev = {}
    for db in (10.0, 15.0):
        rec = stats[db][0]
        de = rec.channel("gnss.east")[w] - twin.channel("gnss.east")[w]
        dn = rec.channel("gnss.north")[w] - twin.channel("gnss.north")[w]
        dev[db] = float(np.mean(np.hypot(de, dn)))
    assert 0 < dev[10.0] < dev[15.0] and dev[15.0] > 0.2
    rec40, fix40 = stats[40.0]
    assert (fix40 == 0).all() and (mean(rec40, "gnss.sats", w) < 1)
    assert np.isnan(rec40.channel("gnss.east")[w]).all()
    assert np.isnan(rec40.channel("gnss.hdop")[w]).all()  # undefined, not a sentinel
    assert (twin.channel("gnss.fix")[w] == 3).all()


def test_tyre_grip_loss_shifts_traction_off_the_wheel(twin, window):
    scale = 0.25
    rec, _ = faulty("tyre_grip_loss", target="rl", friction_scale=scale)
    ratio = abs_current(rec, "rl", window) / abs_current(twin, "rl", window)
    assert ratio < 1.5 * scale  # it cannot transmit more than its friction allows
    assert abs_current(rec, "fl", window) > abs_current(twin, "fl", window)  # same side


def test_tyre_deflation_makes_the_side_fight_itself(twin, window):
    rec, _ = faulty("tyre_deflation", target="fr", radius_scale=0.85)
    # Same wheel speed, smaller radius: the deflated wheel is dragged (brakes) and its
    # same-side partner pushes it; the pair's currents diverge by amperes.
    d_fr = mean(rec, "wheel.fr.current", window) - mean(twin, "wheel.fr.current", window)
    d_rr = mean(rec, "wheel.rr.current", window) - mean(twin, "wheel.rr.current", window)
    assert d_fr < -2.0 and d_rr > 2.0
    assert mean(rec, "battery.current", window) > mean(twin, "battery.current", window) + 1.0


def test_motor_degradation_torque_constant_needs_more_current(twin, window):
    kt = 0.7
    rec, _ = faulty("motor_degradation", target="fl", kt_scale=kt)
    ratio = abs_current(rec, "fl", window) / abs_current(twin, "fl", window)
    assert ratio == pytest.approx(1.0 / kt, rel=0.1)  # same torque, i = tau / (kt K)
    assert abs_current(rec, "rr", window) == pytest.approx(abs_current(twin, "rr", window), rel=0.1)


def test_motor_degradation_resistance_multiplies_copper_loss(twin, window):
    scale = 3.0
    rec, _ = faulty("motor_degradation", target="fl", resistance_scale=scale)
    loss_t = mean(twin, "wheel.fl.current", window, np.square)
    loss_f = scale * mean(rec, "wheel.fl.current", window, np.square)
    assert 0.6 * scale < loss_f / loss_t < 1.1 * scale  # i^2 R, R x scale
    # The winding heats faster than its neighbours' (last second, noise 0.05 K).
    warm = {
        w: float(
            np.mean(rec.channel(f"wheel.{w}.temp")[-50:] - twin.channel(f"wheel.{w}.temp")[-50:])
        )
        for w in WHEELS
    }
    assert warm["fl"] > 0.2 and warm["fl"] > 2 * max(warm["fr"], warm["rl"], warm["rr"])


def test_bearing_drag_adds_drag_times_speed_of_torque(twin, window):
    drag = 0.5
    rec, _ = faulty("bearing_drag", target="rr", drag_nms=drag)
    extra = mean(rec, "wheel.rr.torque", window) - mean(twin, "wheel.rr.torque", window)
    assert extra == pytest.approx(drag * mean(rec, "wheel.rr.speed", window), rel=0.1)
    k = twin.meta["robot"]["motor"]["torque_constant"]
    extra_i = mean(rec, "wheel.rr.current", window) - mean(twin, "wheel.rr.current", window)
    assert extra_i == pytest.approx(extra / k, rel=0.1)


def test_battery_ageing_sags_voltage_by_the_extra_resistance(twin, window):
    scale = 4.0
    rec, _ = faulty("battery_ageing", resistance_scale=scale)
    bat = twin.meta["robot"]["battery"]
    sag = mean(twin, "battery.voltage", window) - mean(rec, "battery.voltage", window)
    i = mean(rec, "battery.current", window)
    # At least the ohmic part (R0), at most ohmic plus the fully charged RC pair (R1).
    assert (scale - 1) * bat["r0"] * i * 0.95 < sag < (scale - 1) * (bat["r0"] + bat["r1"]) * i


def test_imu_drift_adds_exactly_the_ramped_bias(twin, window):
    gyro, accel = np.array([0.0, 0.0, 0.03]), np.array([0.3, -0.2, 0.0])
    rec, fault = faulty(
        "imu_drift",
        profile=Ramp(ramp_s=10.0),
        gyro_bias_rad_s=list(gyro),
        accel_bias_m_s2=list(accel),
    )
    level = np.array([fault.intensity(float(t)) for t in twin.t])
    for axis, j in zip("xyz", range(3), strict=True):
        d_g = rec.channel(f"imu.gyro.{axis}") - twin.channel(f"imu.gyro.{axis}")
        d_a = rec.channel(f"imu.accel.{axis}") - twin.channel(f"imu.accel.{axis}")
        np.testing.assert_allclose(d_g, gyro[j] * level, atol=1e-12)
        np.testing.assert_allclose(d_a, accel[j] * level, atol=1e-12)
    # The attitude filter integrates the gyro bias into a yaw drift.
    yaw_drift = rec.channel("imu.orient.yaw")[-1] - twin.channel("imu.orient.yaw")[-1]
    assert yaw_drift == pytest.approx(0.03 * level.sum() * 0.02, rel=0.2)


def test_encoder_dropout_zeroes_one_wheel_and_a_quarter_of_odometry(twin, window):
    rec, _ = faulty("encoder_dropout", target="fl", profile=Intermittent(period_s=4, duty=0.5))
    on = rec.label == 1
    assert 0.4 < on[window].mean() < 0.6
    assert (rec.channel("wheel.fl.speed")[on] == 0).all()
    assert (twin.channel("wheel.fl.speed")[on] != 0).mean() > 0.5
    ratio = rec.channel("odom.v")[on].mean() / twin.channel("odom.v")[on].mean()
    assert ratio == pytest.approx(0.75, abs=0.05)  # one of four wheels reads 0


@pytest.mark.exact
def test_sensor_freeze_holds_the_last_value(twin, window):
    rec, f = faulty("sensor_freeze", target="imu.gyro.*")
    k0 = round(START * 50)
    for ch in f.channels():
        held = rec.channel(ch)[window]
        assert (held == rec.channel(ch)[k0 - 1]).all()
        assert np.ptp(twin.channel(ch)[window]) > 0
    np.testing.assert_array_equal(rec.channel("imu.accel.x"), twin.channel("imu.accel.x"))


@pytest.mark.exact
def test_gnss_multipath_offsets_the_fix_exactly(twin, window):
    offset = np.array([6.0, -4.0, 2.0])
    rec, _ = faulty("gnss_multipath", offset_m=list(offset))
    w = window & (twin.t >= START + 0.3)  # the first GNSS solution after the start
    d = np.stack(
        [rec.channel(c) - twin.channel(c) for c in ("gnss.east", "gnss.north", "gnss.up")], axis=1
    )[w]
    np.testing.assert_allclose(d, np.broadcast_to(offset, d.shape), atol=1e-9)
    for ch in ("gnss.sats", "gnss.hdop", "gnss.cn0", "gnss.fix"):
        np.testing.assert_array_equal(rec.channel(ch), twin.channel(ch))
