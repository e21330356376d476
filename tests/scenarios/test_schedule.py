"""FaultSchedule: the one loop from faults to effects, labels and observation transforms."""

from __future__ import annotations

import numpy as np
import pytest
from faultbed.scenarios.faults import Ramp, make_fault
from faultbed.scenarios.schedule import FaultSchedule, label_of
from faultbed.sim.channels import CHANNEL_INDEX, CHANNELS
from faultbed.sim.effects import Effects


def _faults():
    return [
        make_fault("power_drain", start=0.1, duration=0.2, parameters={"resistance_ohm": 5.0}),
        make_fault(
            "power_drain",
            start=0.2,
            duration=0.2,
            parameters={"resistance_ohm": 10.0},
            name="second_drain",
        ),
        make_fault(
            "overload",
            start=0.0,
            duration=0.1,
            profile=Ramp(ramp_s=0.08),
            parameters={"mass_kg": 20.0},
        ),
    ]


def test_active_faults_compose_and_are_named_in_order():
    s = FaultSchedule(_faults())
    assert s.apply(0.0) == ()  # a ramp starts at level 0: no effect, no label
    assert s.effects.is_neutral()
    assert s.apply(0.04) == ("overload",)
    assert s.effects.payload_extra_kg == pytest.approx(10.0)
    assert s.apply(0.2) == ("power_drain", "second_drain")
    assert s.effects.parasitic_conductance == pytest.approx(0.3)
    assert s.effects.payload_extra_kg == 0.0  # reset between samples
    assert s.active.tolist() == [True, True, False]
    assert label_of(s.apply(0.2)) == (1, "power_drain+second_drain")
    assert s.apply(0.5) == () and not s.active.any() and s.effects.is_neutral()


def test_no_faults_leaves_the_effects_alone():
    s = FaultSchedule()
    assert s.apply(3.0) == () and s.active.shape == (0,)
    row = np.arange(len(CHANNELS), dtype=float)
    assert s.observe(row) is row


def test_frozen_channels_hold_the_row_before_the_freeze():
    s = FaultSchedule([make_fault("sensor_freeze", target="imu.gyro.*", start=0.04, duration=0.04)])
    seen = []

    def physics(effects: Effects, out):
        k = len(seen)
        seen.append(set(effects.frozen_channels))
        return np.full(len(CHANNELS), float(k))

    rows = [s.sample(k / 50.0, physics)[0] for k in range(5)]
    gz, ax = CHANNEL_INDEX["imu.gyro.z"], CHANNEL_INDEX["imu.accel.x"]
    assert [r[gz] for r in rows] == [0.0, 1.0, 1.0, 1.0, 4.0]
    assert [r[ax] for r in rows] == [0.0, 1.0, 2.0, 3.0, 4.0]
    assert seen[2] == {"imu.gyro.x", "imu.gyro.y", "imu.gyro.z"} and seen[4] == set()


def test_unknown_frozen_channel_is_named():
    class Bad:
        name, kind = "bad", "test"

        def intensity(self, t):
            return 1.0

        def apply(self, effects, level):
            effects.frozen_channels.add("imu.nope")

    s = FaultSchedule([Bad()])
    s.sample(0.0, lambda e, out: np.zeros(len(CHANNELS)))  # nothing to hold yet
    with pytest.raises(ValueError, match=r"frozen_channels: unknown channel 'imu\.nope'"):
        s.sample(0.02, lambda e, out: np.zeros(len(CHANNELS)))
