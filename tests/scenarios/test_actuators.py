"""Actuator failures in the physics: which channels move, by how much, which do not."""

from __future__ import annotations

import numpy as np
import pytest
from faultbed.scenarios.schema import load_scenario

DUR = 30.0
A, B = 500, 1000  # the window 10..20 s


def _pair(line: str, seed: int = 2):
    s = load_scenario("nominal").with_duration(DUR).with_faults([line])
    return s.simulate(seed), s.twin().simulate(seed)


def _mean(rec, channel: str, a: int = A, b: int = B) -> float:
    return float(np.mean(rec.data[a:b, list(rec.channels).index(channel)]))


def test_a_locked_wheel_stops_and_its_motor_stalls():
    f, t = _pair("wheel_lock:start=10,duration=10,target=rl")
    assert abs(_mean(f, "wheel.rl.speed")) < 0.05 * abs(_mean(t, "wheel.rl.speed"))
    assert _mean(f, "wheel.rl.current") > 2.0 * _mean(t, "wheel.rl.current")
    assert _mean(f, "battery.current") > _mean(t, "battery.current")
    assert _mean(f, "odom.v") < 0.8 * _mean(t, "odom.v")  # the robot drags the wheel
    assert f.data[:A].tobytes() == t.data[:A].tobytes()  # nothing before the window


def test_an_open_motor_has_no_torque_and_the_others_carry_the_load():
    f, t = _pair("motor_open:start=10,duration=10,target=fr")
    ch = list(f.channels)
    assert np.all(f.data[A:B, ch.index("wheel.fr.torque")] == 0.0)
    cur = f.data[A:B, ch.index("wheel.fr.current")]
    assert np.abs(cur).max() < 0.3  # the current sensor's noise only (sigma 0.05 A)
    assert np.abs(t.data[A:B, ch.index("wheel.fr.current")]).mean() > 0.5
    assert f.data[:A].tobytes() == t.data[:A].tobytes()


def test_a_saturated_motor_clips_its_current_at_the_limit():
    f, t = _pair("motor_saturation:start=10,duration=10,target=fl,limit_scale=0.2")
    ch = list(f.channels)
    lim = 0.2 * 25.0  # of the driver's 25 A current limit
    cur = f.data[A:B, ch.index("wheel.fl.current")]
    assert np.abs(cur).max() <= lim + 0.3  # plus the sensor's noise
    assert np.abs(t.data[A:B, ch.index("wheel.fl.current")]).max() > lim + 1.0
    torque = f.data[A:B, ch.index("wheel.fl.torque")]
    assert np.abs(torque).max() <= 1.2 * lim + 1e-9  # torque constant 1.2 N·m/A


def test_late_commands_lead_the_motion():
    f, t = _pair("command_delay:start=10,duration=10,delay_s=0.4")
    ch = list(f.channels)
    # cmd.* still record what was sent; the wheels follow it 0.4 s later
    assert not np.array_equal(f.data[A:B, ch.index("wheel.fl.voltage")],
                              t.data[A:B, ch.index("wheel.fl.voltage")])  # fmt: skip
    assert f.data[:A].tobytes() == t.data[:A].tobytes()


@pytest.mark.parametrize(
    ("line", "needle"),
    [
        ("wheel_lock:start=1,duration=2", "target: fault kind 'wheel_lock' needs a wheel target"),
        ("motor_open:start=1,duration=2,target=xx", "target: unknown wheel 'xx'"),
        ("motor_saturation:start=1,duration=2,target=fl,limit_scale=1", "limit_scale: expected"),
        ("motor_saturation:start=1,duration=2,target=fl", "limit_scale: missing"),
        ("command_delay:start=1,duration=2,delay_s=5", "delay_s: 5 s is not shorter"),
        (
            "command_delay:start=1,duration=20,delay_s=11",
            "delay_s: expected a number >= 0.02 and <= 10",
        ),
        ("command_delay:start=1,duration=2,delay_s=0.4,target=fl", "takes no target"),
    ],
)
def test_bad_actuator_faults_are_one_line_errors(line, needle):
    with pytest.raises(ValueError) as err:
        load_scenario("nominal").with_duration(DUR).with_faults([line])
    assert needle in str(err.value) and "\n" not in str(err.value)
