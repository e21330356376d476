"""Physics sanity of the simulator, with numbers."""

from __future__ import annotations

import numpy as np
import pytest
from faultbed.sim.channels import CHANNEL_INDEX, CHANNELS
from faultbed.sim.effects import Effects
from faultbed.sim.simulator import SimConfig, SimStreams, Simulator
from faultbed.sim.terrain import TerrainParams

FLAT = TerrainParams(size_m=60.0, slope_deg=0.0, bumps=0, friction_patches=0)


def _drive(sim, commands):
    e = Effects()
    return np.array([sim.step(v, w, e) for v, w in commands])


def col(rows, name):
    return rows[:, CHANNEL_INDEX[name]]


def test_at_rest_accelerometer_reads_gravity_up():
    rows = _drive(
        Simulator(SimConfig(terrain=FLAT, flat=True), SimStreams.from_seed(3)), [(0.0, 0.0)] * 150
    )
    assert np.mean(col(rows, "imu.accel.z")) == pytest.approx(9.81, abs=0.1)
    assert abs(np.mean(col(rows, "imu.accel.x"))) < 0.1
    assert abs(np.mean(col(rows, "imu.accel.y"))) < 0.1
    for ax in "xyz":
        assert abs(np.mean(col(rows, f"imu.gyro.{ax}"))) < 0.01
    assert np.all(col(rows, "odom.v") == 0.0)
    assert abs(np.mean(col(rows, "imu.orient.roll"))) < 0.01


def test_accelerometer_on_a_grade_sees_gravity_tilted():
    cfg = SimConfig(terrain=TerrainParams(size_m=60, slope_deg=0, bumps=0, grade_deg=6.0))
    rows = _drive(
        Simulator(cfg, SimStreams.from_seed(3)), [(0.0, 0.0)] * 100
    )  # facing east: nose up
    # Specific force is +g up in the world: its body-x component is +g sin(grade).
    ax = np.mean(col(rows, "imu.accel.x"))
    assert ax == pytest.approx(9.81 * np.sin(np.radians(6.0)), abs=0.15)
    assert np.mean(col(rows, "imu.orient.pitch")) == pytest.approx(-np.radians(6.0), abs=0.02)


def _ramp(n_rest=50, n_acc=100, n_cruise=150, v=1.2):
    return (
        [(0.0, 0.0)] * n_rest
        + [(v * (i + 1) / n_acc, 0.0) for i in range(n_acc)]
        + [(v, 0.0)] * n_cruise
    )


def test_battery_current_rises_when_accelerating():
    sim = Simulator(SimConfig(terrain=FLAT, flat=True, payload_kg=15), SimStreams.from_seed(4))
    rows = _drive(sim, _ramp(n_acc=50, n_cruise=200))  # 1.2 m/s^2 for 1 s
    i = col(rows, "battery.current")
    rest, acc, cruise = i[10:50].mean(), i[75:100].mean(), i[200:300].mean()
    # Extra power at the end of the ramp ~ m a v = 70 x 1.2 x 1.0 = 84 W, about 3 A.
    assert acc > cruise + 1.5 and cruise > rest
    # The electronics load alone at rest: 45 W at the pack voltage.
    assert rest == pytest.approx(45.0 / col(rows, "battery.voltage")[10:50].mean(), rel=0.15)
    # Voltage sags under load.
    assert col(rows, "battery.voltage")[60:150].mean() < col(rows, "battery.voltage")[10:50].mean()


def test_battery_current_rises_when_climbing():
    def run(grade):
        terrain = TerrainParams(
            size_m=60, slope_deg=0, bumps=0, friction_patches=0, grade_deg=grade
        )
        return _drive(
            Simulator(SimConfig(terrain=terrain, payload_kg=15), SimStreams.from_seed(4)), _ramp()
        )

    flat, hill = run(0.0), run(5.0)
    climb = col(hill, "battery.current")[200:300].mean()
    level = col(flat, "battery.current")[200:300].mean()
    # Extra power ~ m g v sin(grade) / efficiencies: 70 kg x 9.81 x 1.2 x 0.087 = 72 W.
    assert climb - level > 0.6 * 72.0 / 27.0
    assert np.mean(col(hill, "wheel.fl.torque")[200:300]) > np.mean(
        col(flat, "wheel.fl.torque")[200:300]
    )


def test_motor_law_is_consistent():
    rows = _drive(Simulator(SimConfig(terrain=FLAT, flat=True), SimStreams.from_seed(4)), _ramp())
    v, i, w = (
        col(rows, "wheel.rr.voltage"),
        col(rows, "wheel.rr.current"),
        col(rows, "wheel.rr.speed"),
    )
    # i = (V - K w) / R with K = 1.2, R = 0.35 near 20 C (encoder quantisation and
    # current-sensor noise allow a small residual).
    resid = i[200:] - (v[200:] - 1.2 * w[200:]) / 0.35
    assert np.abs(np.median(resid)) < 0.5
    torque = col(rows, "wheel.rr.torque")
    np.testing.assert_allclose(torque[200:], 1.2 * i[200:], atol=0.5)


def test_gnss_holds_between_updates_and_lags():
    rows = _drive(Simulator(SimConfig(terrain=FLAT, flat=True), SimStreams.from_seed(4)), _ramp())
    east = col(rows, "gnss.east")
    changes = np.flatnonzero(np.diff(east) != 0) + 1
    assert set(np.diff(changes)) == {10}  # 5 Hz in a 50 Hz stream
    assert np.all(col(rows, "gnss.fix") == 3)
    hdop, sats = col(rows, "gnss.hdop"), col(rows, "gnss.sats")
    assert np.all((sats >= 5) & (hdop < 2.0))


def test_row_has_every_channel_and_is_finite_with_a_fix():
    rows = _drive(Simulator(SimConfig(), SimStreams.from_seed(8)), _ramp(10, 50, 40))
    assert rows.shape == (100, len(CHANNELS))
    assert np.isfinite(rows).all()


def test_fix_degrades_3_then_2_then_0_as_cn0_is_suppressed():
    sim = Simulator(SimConfig(terrain=FLAT, flat=True), SimStreams.from_seed(3))
    e = Effects()
    rows = []
    for k in range(1500):  # 0 -> 30 dB over 30 s
        e.gnss_cn0_suppression_db = 30.0 * k / 1500
        rows.append(sim.step(0.0, 0.0, e))
    rows = np.array(rows)
    fix, cn0 = col(rows, "gnss.fix"), col(rows, "gnss.cn0")
    first_2d = np.argmax(fix < 3)
    first_none = np.argmax(fix == 0)
    assert 0 < first_2d < first_none and (fix[first_2d:first_none] == 2).any()
    assert (fix[-100:] == 0).all() and np.isnan(col(rows, "gnss.east")[-100:]).all()
    blocks = cn0.reshape(10, -1).mean(axis=1)
    assert np.all(np.diff(blocks) < 0)  # C/N0 falls with the suppression
    sats = col(rows, "gnss.sats").reshape(10, -1).mean(axis=1)
    assert np.all(np.diff(sats) <= 0.05)
