"""Every Effects field really acts: a change from some sample on moves its channel the
right way, and the run is byte-identical to its fault-free twin before that sample."""

from __future__ import annotations

import numpy as np
import pytest
from faultbed.scenarios.mission import MissionSpec, simulate

ONSET_S = 6.0
K0 = int(ONSET_S * 50)
# A short mission on gentle hills with turns, a fixed payload and no pedestrians.
MISSION = dict(
    duration_s=24.0,  # the route takes longer: the robot is always busy
    waypoints=[[12.0, 0.0], [12.0, 10.0], [0.0, 10.0], [0.0, 0.0]],
    terrain_slope_deg=2.0,
    terrain_friction_patches=0,
    pedestrian_rate_per_min=0.0,
    payload_kg=[10.0, 10.0],
    battery_soc=[0.8, 0.8],
)
SEED = 5


class StepFault:
    """A minimal fault (the protocol of docs/architecture.md): a step at ``start``."""

    kind = "test"

    def __init__(self, name, fn, start=ONSET_S):
        self.name, self.fn, self.start = name, fn, start

    def intensity(self, t: float) -> float:
        return 1.0 if t >= self.start - 1e-9 else 0.0

    def apply(self, effects, level: float) -> None:
        self.fn(effects)

    def window(self) -> dict:
        return {"name": self.name, "kind": self.kind, "start": self.start, "end": None}


@pytest.fixture(scope="module")
def twin():
    return simulate(MissionSpec(**MISSION), SEED)


def _run(name, fn):
    return simulate(MissionSpec(**MISSION), SEED, faults=[StepFault(name, fn)])


def _after(rec, ch):
    return rec.channel(ch)[K0 + 25 :]


def _set(attr, value):
    def fn(e):
        setattr(e, attr, value)

    return fn


def _item(attr, index, value):
    def fn(e):
        getattr(e, attr)[index] = value

    return fn


def _check_twin(rec, twin):
    """Identical bytes before the onset, labels exactly where the fault is."""
    assert rec.data[:K0].tobytes() == twin.data[:K0].tobytes()
    assert rec.label[:K0].sum() == 0 and rec.label[K0:].all()
    assert rec.fault[K0] == rec.meta["faults"][0]["name"]


def _mean_abs_currents(rec):
    return np.mean(sum(np.abs(_after(rec, f"wheel.{w}.current")) for w in ("fl", "fr", "rl", "rr")))


def test_payload_mass_raises_drive_currents(twin):
    rec = _run("payload", _set("payload_extra_kg", 40.0))
    _check_twin(rec, twin)
    assert _mean_abs_currents(rec) > 1.1 * _mean_abs_currents(twin)


def test_payload_com_left_rolls_left(twin):
    def fn(e):
        e.payload_extra_kg = 20.0
        e.payload_com_offset[1] = 0.25

    rec = _run("com", fn)
    _check_twin(rec, twin)
    # Left side sinks on its suspension: roll about +x (forward) becomes negative.
    d = np.mean(_after(rec, "imu.orient.roll") - _after(twin, "imu.orient.roll"))
    assert d < -0.002


def test_motor_resistance_heats_the_winding(twin):
    rec = _run("res", _item("motor_resistance_scale", 0, 3.0))
    _check_twin(rec, twin)
    rise = rec.channel("wheel.fl.temp")[-50:].mean() - rec.channel("wheel.fl.temp")[K0]
    rise_twin = twin.channel("wheel.fl.temp")[-50:].mean() - twin.channel("wheel.fl.temp")[K0]
    assert rise > 1.5 * rise_twin + 0.1
    # The other motors are not touched.
    np.testing.assert_allclose(
        rec.channel("wheel.rr.temp")[-50:].mean(),
        twin.channel("wheel.rr.temp")[-50:].mean(),
        atol=0.3,
    )


def test_motor_kt_loss_raises_current(twin):
    rec = _run("kt", _item("motor_kt_scale", 1, 0.5))
    _check_twin(rec, twin)
    a = np.mean(np.abs(_after(rec, "wheel.fr.current")))
    b = np.mean(np.abs(_after(twin, "wheel.fr.current")))
    assert a > 1.3 * b


def _turning_currents(rec):
    turning = np.abs(_after(rec, "cmd.w")) > 0.5
    currents = sum(np.abs(_after(rec, f"wheel.{w}.current")) for w in ("fl", "fr", "rl", "rr"))
    return np.mean(currents[turning])


def test_low_wheel_friction_lowers_scrub_currents(twin):
    rec = _run("ice", _set("wheel_friction_scale", np.full(4, 0.3)))
    _check_twin(rec, twin)
    # Skid steering scrubs the tyres sideways in turns: less friction, less torque.
    assert _turning_currents(rec) < 0.7 * _turning_currents(twin)


def test_smaller_wheel_tilts_its_corner_down(twin):
    rec = _run("tyre", _item("wheel_radius_scale", 0, 0.85))
    _check_twin(rec, twin)
    # Front-left corner lower: nose down (pitch > 0 about +y) and left down (roll < 0).
    dp = np.mean(_after(rec, "imu.orient.pitch") - _after(twin, "imu.orient.pitch"))
    dr = np.mean(_after(rec, "imu.orient.roll") - _after(twin, "imu.orient.roll"))
    assert dp > 0.005 and dr < -0.005


def test_bearing_drag_raises_that_wheels_current(twin):
    rec = _run("drag", _item("bearing_drag", 2, 1.0))
    _check_twin(rec, twin)
    moving = np.abs(_after(twin, "wheel.rl.speed")) > 3.0
    d = (
        _after(rec, "wheel.rl.current")[moving].mean()
        - _after(twin, "wheel.rl.current")[moving].mean()
    )
    assert d > 2.0


def test_parasitic_conductance_adds_v_times_g(twin):
    g = 0.2
    rec = _run("drain", _set("parasitic_conductance", g))
    _check_twin(rec, twin)
    extra = np.mean(_after(rec, "battery.current") - _after(twin, "battery.current"))
    expected = g * np.mean(_after(rec, "battery.voltage"))
    assert abs(extra - expected) < 0.1 * expected
    assert np.mean(_after(rec, "battery.soc")) < np.mean(_after(twin, "battery.soc"))


def test_battery_resistance_deepens_sag(twin):
    rec = _run("age", _set("battery_resistance_scale", 6.0))
    _check_twin(rec, twin)
    dv = np.mean(_after(twin, "battery.voltage") - _after(rec, "battery.voltage"))
    # Extra ohmic drop: 5 * R0 * mean current (R0 = 0.06 ohm), at least half of it.
    i = np.mean(_after(twin, "battery.current"))
    assert dv > 0.5 * 5 * 0.06 * i


def test_gyro_bias_shifts_rate_and_drifts_yaw(twin):
    rec = _run("gyro", _item("imu_gyro_bias", 2, 0.05))
    _check_twin(rec, twin)
    d = _after(rec, "imu.gyro.z") - _after(twin, "imu.gyro.z")
    np.testing.assert_allclose(d, 0.05, atol=1e-9)
    yaw = np.unwrap(rec.channel("imu.orient.yaw")) - np.unwrap(twin.channel("imu.orient.yaw"))
    assert yaw[-1] == pytest.approx(0.05 * (24.0 - ONSET_S), rel=0.05)


def test_accel_bias_shifts_accel_and_tilt(twin):
    rec = _run("acc", _item("imu_accel_bias", 0, 0.5))
    _check_twin(rec, twin)
    d = _after(rec, "imu.accel.x") - _after(twin, "imu.accel.x")
    np.testing.assert_allclose(d, 0.5, atol=1e-9)
    # Levelling from a biased accelerometer reads the nose up (pitch falls by b/g).
    dp = rec.channel("imu.orient.pitch")[-50:] - twin.channel("imu.orient.pitch")[-50:]
    assert np.mean(dp) == pytest.approx(-0.5 / 9.81, rel=0.1)


@pytest.mark.parametrize("db", [8.0, 30.0])
def test_cn0_suppression_degrades_then_loses_the_fix(twin, db):
    rec = _run("jam", _set("gnss_cn0_suppression_db", db))
    _check_twin(rec, twin)
    cn0 = np.mean(_after(rec, "gnss.cn0"))
    assert cn0 < np.mean(_after(twin, "gnss.cn0")) - 0.5 * min(db, 15.0)
    assert np.mean(_after(rec, "gnss.sats")) < np.mean(_after(twin, "gnss.sats"))
    fix = _after(rec, "gnss.fix")
    east = _after(rec, "gnss.east")
    if db >= 30.0:
        assert (fix == 0).all() and np.isnan(east).all()
        assert np.isnan(_after(rec, "gnss.speed")).all()
        assert np.isnan(_after(rec, "gnss.hdop")).all()
    else:
        assert np.isfinite(east).all() and np.mean(_after(rec, "gnss.hdop")) > np.mean(
            _after(twin, "gnss.hdop")
        )
    # NaN exactly where there is no fix.
    for ch in ("gnss.north", "gnss.hdop"):
        assert np.array_equal(np.isnan(rec.channel(ch)), rec.channel("gnss.fix") == 0)


def test_gnss_offset_shifts_position_exactly(twin):
    rec = _run("spoof", _set("gnss_offset_enu", np.array([5.0, -3.0, 1.0])))
    _check_twin(rec, twin)
    for ch, off in (("gnss.east", 5.0), ("gnss.north", -3.0), ("gnss.up", 1.0)):
        np.testing.assert_allclose(_after(rec, ch) - _after(twin, ch), off, atol=1e-9)


def test_encoder_dropout_zeroes_speed_and_odometry_sees_it(twin):
    rec = _run("enc", _item("encoder_dropout", 0, True))
    _check_twin(rec, twin)
    assert (_after(rec, "wheel.fl.speed") == 0.0).all()
    moving = _after(twin, "odom.v") > 0.8
    assert np.mean(_after(rec, "odom.v")[moving]) < 0.85 * np.mean(_after(twin, "odom.v")[moving])


def test_frozen_channels_hold_their_last_value(twin):
    def fn(e):
        e.frozen_channels.update({"imu.accel.z", "battery.voltage"})

    rec = _run("freeze", fn)
    _check_twin(rec, twin)
    for ch in ("imu.accel.z", "battery.voltage"):
        x = rec.channel(ch)
        assert (x[K0:] == x[K0 - 1]).all()
    assert not (rec.channel("imu.accel.x")[K0:] == rec.channel("imu.accel.x")[K0 - 1]).all()


def test_unknown_frozen_channel_is_refused():
    def fn(e):
        e.frozen_channels.add("imu.nope")

    spec = MissionSpec(**{**MISSION, "duration_s": 7.0})
    with pytest.raises(ValueError, match=r"imu\.nope"):
        simulate(spec, SEED, faults=[StepFault("bad", fn)])
