"""The generic sensor fault: every mode, its derived channels, its bounds."""

from __future__ import annotations

import numpy as np
import pytest
from faultbed.scenarios.schema import load_scenario

BASE = load_scenario("nominal").with_duration(20)
A, B = 250, 500  # the window 5..10 s in samples


@pytest.fixture(scope="module")
def twin():
    return BASE.simulate(3)


def _run(line: str):
    return BASE.with_faults([line]).simulate(3)


def _moved(rec, twin) -> tuple[set[str], float]:
    f, t = np.nan_to_num(rec.data, nan=1e9), np.nan_to_num(twin.data, nan=1e9)
    d = np.abs(f - t)
    outside = float(max(d[:A].max(), d[B:].max()))
    return {c for c, m in zip(rec.channels, d.max(axis=0) > 0, strict=True) if m}, outside


W = "sensor:start=5,duration=5,"


@pytest.mark.parametrize(
    ("line", "moved"),
    [
        (W + "target=wheel.fr.speed,mode=bias,offset=1", {"wheel.fr.speed", "odom.v", "odom.w"}),
        (W + "target=odom.v,mode=bias,offset=1", {"odom.v"}),
        (W + "target=imu.gyro.*,mode=noise,sigma=0.1", {"imu.gyro.x", "imu.gyro.y", "imu.gyro.z"}),
        (W + "target=battery.voltage,mode=stuck", {"battery.voltage", "battery.power"}),
        (W + "target=imu.accel.x,mode=dropout", {"imu.accel.x"}),
        (W + "target=imu.gyro.z,mode=delay,delay_s=0.5", {"imu.gyro.z"}),
        (W + "target=battery.current,mode=quantise,step=1", {"battery.current", "battery.power"}),
        (W + "target=imu.accel.z,mode=spike,rate_hz=2,amplitude=5", {"imu.accel.z"}),
        (W + "target=battery.current,mode=gain,gain=2", {"battery.current", "battery.power"}),
    ],
)
def test_each_mode_moves_its_channels_and_what_is_derived_from_them_only(twin, line, moved):
    rec = _run(line)
    got, outside = _moved(rec, twin)
    assert got == moved and outside == 0.0  # what the robot did is unchanged: the twin's
    assert rec.label.sum() == B - A


def test_the_readings_are_the_modes_formulas(twin):
    ch = list(twin.channels)
    i = ch.index("battery.voltage")
    r = _run(W + "target=battery.voltage,mode=stuck")
    assert np.all(r.data[A:B, i] == twin.data[A - 1, i])  # the value before the window
    j = ch.index("battery.power")
    k = ch.index("battery.current")
    assert np.allclose(r.data[A:B, j], r.data[A:B, i] * r.data[A:B, k], rtol=1e-12)
    g = ch.index("imu.gyro.z")
    r = _run(W + "target=imu.gyro.z,mode=delay,delay_s=0.5")
    assert np.array_equal(r.data[A + 25 : B, g], twin.data[A : B - 25, g])  # 25 samples late
    assert np.all(r.data[A : A + 25, g] == twin.data[A, g])  # the lag builds from the onset
    r = _run(W + "target=battery.current,mode=quantise,step=0.5")
    q = r.data[A:B, k]
    assert np.allclose(q, 0.5 * np.round(twin.data[A:B, k] / 0.5)) and np.allclose(
        q * 2, np.round(q * 2)
    )
    r = _run(W + "target=wheel.fr.speed,mode=gain,gain=1.5")
    fr = ch.index("wheel.fr.speed")
    assert np.allclose(r.data[A:B, fr], 1.5 * twin.data[A:B, fr], rtol=1e-12)
    r = _run(W + "target=imu.accel.x,mode=dropout")
    assert np.isnan(r.data[A:B, ch.index("imu.accel.x")]).all()


def test_random_modes_are_the_same_bytes_per_seed_and_differ_between_seeds():
    line = W + "target=imu.gyro.*,mode=noise,sigma=0.1"
    s = BASE.with_faults([line])
    a, b, c = s.simulate(3), s.simulate(3), s.simulate(4)
    assert a.data.tobytes() == b.data.tobytes()
    g = list(a.channels).index("imu.gyro.x")
    assert not np.array_equal(a.data[A:B, g] - s.twin().simulate(3).data[A:B, g],
                              c.data[A:B, g] - s.twin().simulate(4).data[A:B, g])  # fmt: skip


@pytest.mark.parametrize(
    ("line", "needle"),
    [
        (W + "target=imu.gyro.z,mode=wobble", "mode: expected one of bias, gain, noise"),
        (W + "target=imu.gyro.z,mode=noise", "sigma: mode 'noise' needs sigma > 0"),
        (W + "target=imu.gyro.z,mode=bias", "offset: mode 'bias' needs a non-zero offset"),
        (W + "target=imu.gyro.z,mode=delay,delay_s=9", "delay_s: 9 s is not shorter than the"),
        (W + "target=imu.gyro.z,mode=spike,rate_hz=1", "amplitude: mode 'spike' needs"),
        (W + "target=nope.*,mode=dropout", "target: 'nope.*' matches no channel"),
        (W + "mode=dropout", "target: fault kind 'sensor' needs a channel target"),
        (W + "target=imu.gyro.z,mode=noise,sigma=-1", "sigma: expected a number >= 0"),
    ],
)
def test_bad_sensor_faults_are_one_line_errors(line, needle):
    with pytest.raises(ValueError) as err:
        BASE.with_faults([line])
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_the_library_scenario_biases_the_odometry_with_its_encoder():
    s = load_scenario("sensor").with_duration(30)
    f, t = s.simulate(1), s.twin().simulate(1)
    moved, _ = _moved(f, t)
    assert moved == {"wheel.fr.speed", "odom.v", "odom.w"}
