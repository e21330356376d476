"""Fault protocol: registry, exact intensities, effects, windows, parameter checks."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
import pytest
from faultbed.scenarios.faults import (
    Abrupt,
    Fault,
    Intermittent,
    Ramp,
    fault_class,
    fault_kinds,
    make_fault,
    param,
    register_fault,
)
from faultbed.scenarios.faults import base as fault_base
from faultbed.sim.channels import CHANNEL_NAMES
from faultbed.sim.effects import Effects

# Minimal valid parameters per kind (and a target where the kind takes one).
EXAMPLES = {
    "overload": ({"mass_kg": 30.0, "com_offset_m": [0.1, 0.0, 0.05]}, None),
    "power_drain": ({"resistance_ohm": 8.0}, None),
    "gnss_jamming": ({"suppression_db": 30.0}, None),
    "tyre_grip_loss": ({"friction_scale": 0.3}, "rl"),
    "tyre_deflation": ({"radius_scale": 0.85}, "fr"),
    "motor_degradation": ({"resistance_scale": 2.0, "kt_scale": 0.7}, "fl"),
    "bearing_drag": ({"drag_nms": 0.4}, "rr"),
    "battery_ageing": ({"resistance_scale": 3.0}, None),
    "imu_drift": ({"gyro_bias_rad_s": [0.0, 0.0, 0.02], "accel_bias_m_s2": [0.1, 0, 0]}, None),
    "encoder_dropout": ({}, "fl"),
    "sensor_freeze": ({}, "imu.gyro.*"),
    "gnss_multipath": ({"offset_m": [4.0, -3.0, 1.0]}, None),
}


def example(kind: str, **kw) -> Fault:
    params, target = EXAMPLES[kind]
    args = {"start": 1.0, "duration": 2.0, "target": target, "parameters": params}
    args.update(kw)
    return make_fault(kind, **args)


def test_registry_has_the_paper_kinds_and_five_more():
    kinds = fault_kinds()
    assert {"overload", "power_drain", "gnss_jamming"} <= set(kinds)
    assert len(kinds) >= 8
    assert set(EXAMPLES) <= set(kinds)  # every kind below is exercised
    for kind, cls in kinds.items():
        assert cls.kind == kind and issubclass(cls, Fault) and cls.summary()


def test_new_kind_registers_without_editing_anything_else():
    @register_fault
    @dataclass(frozen=True, kw_only=True)
    class TestHeater(Fault):
        """A test-only kind: warms the battery."""

        kind = "test_heater_xyz"
        watts: float = param(unit="W", doc="heating power", low=0, low_open=True)

        def apply(self, effects, level):
            effects.parasitic_conductance += level * self.watts / 48.0**2

    try:
        f = make_fault("test_heater_xyz", start=0, duration=1, parameters={"watts": 96})
        e = Effects()
        f.apply(e, 1.0)
        assert e.parasitic_conductance == pytest.approx(96 / 48.0**2)
        assert "test_heater_xyz" in fault_kinds()
        # The scenario format accepts it at once.
        from faultbed.scenarios.schema import parse_scenario

        doc = {
            "mission": {"duration_s": 5},
            "faults": [
                {"kind": "test_heater_xyz", "start": 1, "duration": 2, "parameters": {"watts": 10}}
            ],
        }
        assert parse_scenario(doc, name="t", source="t.toml").faults[0].watts == 10.0

        @dataclass(frozen=True, kw_only=True)
        class Clash(Fault):
            kind = "test_heater_xyz"

        with pytest.raises(ValueError, match="already registered"):
            register_fault(Clash)
    finally:
        fault_base._REGISTRY.pop("test_heater_xyz", None)


def expected_active(profile: str, start, duration, ramp=None, period=None, duty=None, n=0):
    """Independent exact reference: rational sample times k/50 against the window."""
    s, d = Fraction(str(start)), Fraction(str(duration))
    out = np.zeros(n, dtype=bool)
    for k in range(n):
        t = Fraction(k, 50)
        if not (s <= t < s + d):
            continue
        if profile == "ramp":
            out[k] = t > s  # a ramp is exactly 0 at its start
        elif profile == "intermittent":
            p, q = Fraction(str(period)), Fraction(str(duty))
            out[k] = (t - s) % p < q * p
        else:
            out[k] = True
    return out


@pytest.mark.exact
@pytest.mark.parametrize("profile", ["abrupt", "ramp", "intermittent"])
def test_intensity_is_exact_at_sample_times(profile):
    rng = np.random.default_rng(7)
    n = 2000
    t_div = np.arange(n) / 50.0  # how the time base computes them
    t_mul = 0.02 * np.arange(n)  # how the architecture page writes them
    for _ in range(40):
        # Centisecond boundaries: half of them fall between samples, half on them.
        start = int(rng.integers(0, 2500)) / 100
        duration = int(rng.integers(1, 1500)) / 100
        ramp = int(rng.integers(1, 800)) / 100
        period = int(rng.integers(1, 60)) / 10
        duty = float(rng.choice([0.1, 0.25, 0.3, 0.5, 0.7, 1.0]))
        prof = {
            "abrupt": Abrupt(),
            "ramp": Ramp(ramp_s=ramp),
            "intermittent": Intermittent(period_s=period, duty=duty),
        }[profile]
        f = make_fault(
            "power_drain",
            start=start,
            duration=duration,
            profile=prof,
            parameters={"resistance_ohm": 5.0},
        )
        want = expected_active(profile, start, duration, ramp, period, duty, n)
        for times in (t_div, t_mul):
            level = np.array([f.intensity(float(t)) for t in times])
            assert np.all((level >= 0) & (level <= 1))
            np.testing.assert_array_equal(level > 0, want, err_msg=f"{f}")


def test_ramp_levels_follow_the_ramp_time():
    f = example("power_drain", start=10.0, duration=30.0, profile=Ramp(ramp_s=8.0))
    assert f.intensity(10.0) == 0.0
    assert f.intensity(12.0) == pytest.approx(0.25)
    assert f.intensity(14.0) == pytest.approx(0.5)
    assert f.intensity(18.0) == 1.0 and f.intensity(39.98) == 1.0
    assert f.intensity(40.0) == 0.0 and f.intensity(9.98) == 0.0


def test_intermittent_duty_fraction():
    f = example(
        "encoder_dropout", start=2.0, duration=40.0, profile=Intermittent(period_s=4.0, duty=0.3)
    )
    t = np.arange(0, 50, 0.02)
    on = np.array([f.intensity(float(x)) > 0 for x in t])
    inside = (t >= 2.0 - 1e-9) & (t < 42.0 - 1e-9)
    assert not on[~inside].any()
    assert on[inside].mean() == pytest.approx(0.3, abs=1e-9)


def _apply(kind: str, level: float) -> Effects:
    e = Effects()
    example(kind).apply(e, level)
    return e


def test_every_kind_moves_its_own_hook_and_nothing_else():
    hooks = {
        "overload": {"payload_extra_kg", "payload_com_offset"},
        "power_drain": {"parasitic_conductance"},
        "gnss_jamming": {"gnss_cn0_suppression_db"},
        "tyre_grip_loss": {"wheel_friction_scale"},
        "tyre_deflation": {"wheel_radius_scale"},
        "motor_degradation": {"motor_resistance_scale", "motor_kt_scale"},
        "bearing_drag": {"bearing_drag"},
        "battery_ageing": {"battery_resistance_scale"},
        "imu_drift": {"imu_gyro_bias", "imu_accel_bias"},
        "encoder_dropout": {"encoder_dropout"},
        "sensor_freeze": {"frozen_channels"},
        "gnss_multipath": {"gnss_offset_enu"},
    }
    neutral = Effects()
    for kind, fields in hooks.items():
        e = _apply(kind, 1.0)
        changed = set()
        for name in (f.name for f in dataclasses.fields(Effects)):
            a, b = getattr(e, name), getattr(neutral, name)
            same = np.array_equal(a, b) if isinstance(b, np.ndarray) else a == b
            if not same:
                changed.add(name)
        assert changed == fields, kind


def test_effect_values_scale_with_level():
    e = _apply("overload", 0.5)
    assert e.payload_extra_kg == pytest.approx(15.0)
    np.testing.assert_allclose(e.payload_com_offset, [0.05, 0.0, 0.025])
    assert _apply("power_drain", 1.0).parasitic_conductance == pytest.approx(1 / 8.0)
    assert _apply("power_drain", 0.25).parasitic_conductance == pytest.approx(0.25 / 8.0)
    assert _apply("gnss_jamming", 0.5).gnss_cn0_suppression_db == pytest.approx(15.0)
    np.testing.assert_allclose(_apply("tyre_grip_loss", 1.0).wheel_friction_scale, [1, 1, 0.3, 1])
    np.testing.assert_allclose(_apply("tyre_grip_loss", 0.5).wheel_friction_scale, [1, 1, 0.65, 1])
    np.testing.assert_allclose(_apply("tyre_deflation", 1.0).wheel_radius_scale, [1, 0.85, 1, 1])
    e = _apply("motor_degradation", 0.5)
    np.testing.assert_allclose(e.motor_resistance_scale, [1.5, 1, 1, 1])
    np.testing.assert_allclose(e.motor_kt_scale, [0.85, 1, 1, 1])
    np.testing.assert_allclose(_apply("bearing_drag", 0.5).bearing_drag, [0, 0, 0, 0.2])
    assert _apply("battery_ageing", 0.5).battery_resistance_scale == pytest.approx(2.0)
    e = _apply("imu_drift", 0.5)
    np.testing.assert_allclose(e.imu_gyro_bias, [0, 0, 0.01])
    np.testing.assert_allclose(e.imu_accel_bias, [0.05, 0, 0])
    assert _apply("encoder_dropout", 0.01).encoder_dropout.tolist() == [1, 0, 0, 0]
    assert _apply("sensor_freeze", 1.0).frozen_channels == {
        "imu.gyro.x",
        "imu.gyro.y",
        "imu.gyro.z",
    }
    np.testing.assert_allclose(_apply("gnss_multipath", 0.5).gnss_offset_enu, [2, -1.5, 0.5])


def test_overlapping_faults_compose():
    e = Effects()
    make_fault(
        "tyre_grip_loss", start=0, duration=1, target="fl", parameters={"friction_scale": 0.5}
    ).apply(e, 1.0)
    make_fault(
        "tyre_grip_loss",
        start=0,
        duration=1,
        target="fl",
        name="second",
        parameters={"friction_scale": 0.5},
    ).apply(e, 1.0)
    make_fault("power_drain", start=0, duration=1, parameters={"resistance_ohm": 10}).apply(e, 1)
    make_fault("power_drain", start=0, duration=1, parameters={"resistance_ohm": 5}).apply(e, 1)
    assert e.wheel_friction_scale[0] == pytest.approx(0.25)
    assert e.parasitic_conductance == pytest.approx(0.1 + 0.2)


def test_window_is_json_ready_metadata():
    import json

    f = example("gnss_jamming", start=5.0, duration=10.0, profile=Ramp(ramp_s=2.0), name="jam")
    w = f.window()
    assert w == {
        "name": "jam",
        "kind": "gnss_jamming",
        "start": 5.0,
        "end": 15.0,
        "profile": "ramp",
        "target": None,
        "parameters": {"ramp_s": 2.0, "suppression_db": 30.0},
    }
    json.dumps([example(k).window() for k in EXAMPLES], allow_nan=False)


def test_sensor_freeze_target_by_name_or_glob():
    one = make_fault("sensor_freeze", start=0, duration=1, target="battery.voltage")
    assert one.channels() == ("battery.voltage",)
    wheels = make_fault("sensor_freeze", start=0, duration=1, target="wheel.*.speed")
    assert len(wheels.channels()) == 4 and set(wheels.channels()) <= set(CHANNEL_NAMES)


@pytest.mark.parametrize(
    ("kind", "kw", "message"),
    [
        ("warp_drive", {}, "kind: unknown fault kind 'warp_drive'; known kinds: battery_ageing"),
        ("power_drain", {"parameters": {}}, "parameters.resistance_ohm: missing"),
        (
            "power_drain",
            {"parameters": {"resistance_ohm": -2.0}},
            "parameters.resistance_ohm: expected a number > 0 (ohm), got -2.0",
        ),
        (
            "power_drain",
            {"parameters": {"resistance_ohm": "8"}},
            "parameters.resistance_ohm: expected a number > 0 (ohm), got '8'",
        ),
        (
            "power_drain",
            {"parameters": {"resistance_ohm": 8, "volts": 3}},
            "parameters.volts: unknown parameter of 'power_drain'; expected one of: resistance_ohm",
        ),
        (
            "overload",
            {"parameters": {"mass_kg": 10, "com_offset_m": [0.1, 0.2]}},
            "parameters.com_offset_m: expected a list of 3 numbers (m)",
        ),
        (
            "tyre_grip_loss",
            {"target": "fx", "parameters": {"friction_scale": 0.5}},
            "target: unknown wheel 'fx'; expected one of fl, fr, rl, rr",
        ),
        (
            "tyre_grip_loss",
            {"parameters": {"friction_scale": 0.5}},
            "target: fault kind 'tyre_grip_loss' needs a wheel target",
        ),
        (
            "power_drain",
            {"target": "fl", "parameters": {"resistance_ohm": 5}},
            "target: fault kind 'power_drain' takes no target",
        ),
        ("sensor_freeze", {"target": "lidar.*"}, "target: 'lidar.*' matches no channel"),
        (
            "power_drain",
            {"duration": -1.0, "parameters": {"resistance_ohm": 5}},
            "duration: expected > 0 seconds, got -1",
        ),
        (
            "power_drain",
            {"start": -0.5, "parameters": {"resistance_ohm": 5}},
            "start: expected >= 0 seconds",
        ),
        (
            "motor_degradation",
            {"target": "fl", "parameters": {}},
            "motor_degradation needs resistance_scale > 1 or kt_scale < 1",
        ),
        (
            "gnss_multipath",
            {"parameters": {"offset_m": [0, 0, 0]}},
            "offset_m: expected a non-zero",
        ),
        (
            "power_drain",
            {"name": "a+b", "parameters": {"resistance_ohm": 5}},
            "name: '+' separates",
        ),
    ],
)
def test_bad_fault_definitions_name_the_field(kind, kw, message):
    args = {"start": 1.0, "duration": 2.0, **kw}
    with pytest.raises(ValueError) as err:
        make_fault(kind, **args)
    assert message in str(err.value)
    assert "\n" not in str(err.value)


def test_unknown_kind_lists_every_known_kind():
    with pytest.raises(ValueError) as err:
        fault_class("nope")
    for kind in fault_kinds():
        assert kind in str(err.value)
