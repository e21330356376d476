"""Ground truth from the twin: the affected channels and the observable label, checked
against the physics of each fault."""

from __future__ import annotations

import json

import numpy as np
import pytest
from faultbed.scenarios.recording import Recording
from faultbed.scenarios.schema import load_scenario
from faultbed.scenarios.truth import (
    AFFECTED_AT,
    CAP,
    OBSERVABLE_AT,
    deviations,
    ground_truth,
    read_truth,
    truth_path,
)

from tests.cli_helpers import run_cli


def _truth(line: str, seed: int = 3, duration: float = 40.0) -> dict:
    s = load_scenario("nominal").with_duration(duration).with_faults([line])
    return ground_truth(s.simulate(seed), s.twin().simulate(seed))


def _wheel(prefix: str) -> set[str]:
    return {f"wheel.{w}.{prefix}" for w in ("fl", "fr", "rl", "rr")}


def test_a_power_drain_moves_the_battery_not_the_wheels():
    (w,) = _truth("power_drain:start=10,duration=20,resistance_ohm=8")["windows"]
    assert {"battery.current", "battery.power", "battery.voltage"} <= set(w["affected"])
    assert set(w["affected"]) <= {c for c in w["scores"] if c.startswith("battery.")}
    assert all(w["scores"][c] == 0.0 for c in _wheel("speed") | _wheel("current"))
    assert w["observable_share"] == 1.0


def test_gnss_jamming_moves_the_receiver_only():
    (w,) = _truth("gnss_jamming:start=10,duration=20,suppression_db=30")["windows"]
    assert {"gnss.cn0", "gnss.sats"} <= set(w["affected"])
    assert all(c.startswith("gnss.") for c in w["affected"])


def test_an_imu_drift_moves_the_gyro_and_a_freeze_the_frozen_channels():
    (w,) = _truth("imu_drift:start=10,duration=20,gyro_bias_rad_s=[0, 0, 0.02]")["windows"]
    assert w["affected"][0] == "imu.gyro.z" and not any(
        c.startswith(("wheel.", "battery.", "gnss.")) for c in w["affected"]
    )
    (w,) = _truth("sensor_freeze:start=10,duration=20,target=imu.gyro.*")["windows"]
    assert set(w["affected"]) <= {"imu.gyro.x", "imu.gyro.y", "imu.gyro.z"}
    assert "imu.gyro.z" in w["affected"]


def test_an_encoder_dropout_moves_its_wheel_and_the_odometry_and_through_the_loop_more():
    (w,) = _truth("encoder_dropout:start=10,duration=20,target=fr")["windows"]
    top = w["affected"][:8]
    assert "wheel.fr.speed" in top and {"odom.v", "odom.w"} & set(top)
    # the controller reads the encoders: the commands and the other wheels follow
    assert {"cmd.w", "wheel.rr.speed"} <= set(w["affected"])


def test_observable_is_inside_the_injected_windows_and_the_rule_holds():
    s = (
        load_scenario("nominal")
        .with_duration(40)
        .with_faults(["overload:start=10,duration=20,mass_kg=25"])
    )
    f, t = s.simulate(3), s.twin().simulate(3)
    truth = ground_truth(f, t)
    d = deviations(f.data, t.data)
    obs = np.zeros(f.n_samples, dtype=bool)
    for a, b in truth["observable_runs"]:
        obs[a:b] = True
    expect = (f.label > 0) & (d.max(axis=1) >= OBSERVABLE_AT)
    assert np.array_equal(obs, expect) and not (obs & (f.label == 0)).any()
    assert truth["observable_steps"] == int(expect.sum()) <= truth["labelled_steps"]
    (w,) = truth["windows"]
    a, b = 500, 1500
    assert np.allclose([w["scores"][c] for c in f.channels], d[a:b].mean(axis=0), atol=1e-6)
    assert w["affected"] == [c for c in w["affected"] if w["scores"][c] >= AFFECTED_AT]
    # an overload is not visible at every step (the robot waits at waypoints, turns)
    assert 0.0 < w["observable_share"] < 1.0


def test_deviations_of_nan_and_the_cap():
    f = np.array([[np.nan, 1.0], [np.nan, 2.0], [1.0, 1e9]])
    t = np.array([[np.nan, 1.0], [0.0, 1.0], [1.0, 1.0]])
    d = deviations(f, t)
    assert d[0, 0] == 0.0 and d[1, 0] == CAP and d[2, 1] == CAP and d[0, 1] == 0.0
    with pytest.raises(ValueError, match="twin has shape"):
        deviations(f, t[:2])


def test_a_recording_that_is_not_the_twin_is_refused():
    s = load_scenario("power_drain").with_duration(6)
    f = s.simulate(1)
    with pytest.raises(ValueError, match="twin: it has fault labels"):
        ground_truth(f, f)
    with pytest.raises(ValueError, match="twin: not the same mission"):
        ground_truth(f, s.twin().simulate(2))


def test_generate_twin_writes_the_truth_and_inspect_shows_it(tmp_path, capsys):
    out = tmp_path / "rec"
    code, stdout, err = run_cli(
        capsys, "generate", "-s", "power_drain", "--seed", "2", "--duration", "12", "--twin",
        "-o", str(out),
    )  # fmt: skip
    assert code == 0, err
    rec = out / "power_drain_seed2.parquet"
    assert sorted(p.name for p in out.iterdir()) == [
        "power_drain_seed2.parquet", "power_drain_seed2.truth.json",
        "power_drain_seed2_twin.parquet",
    ]  # fmt: skip
    assert stdout.split() == [str(out / "power_drain_seed2.parquet"),
                              str(out / "power_drain_seed2_twin.parquet")]  # fmt: skip
    doc = read_truth(rec)
    assert doc["twin"] == "power_drain_seed2_twin.parquet"
    again = ground_truth(Recording.read(rec), Recording.read(out / doc["twin"]))
    assert json.loads(json.dumps(again))["windows"] == doc["windows"]
    code, stdout, _ = run_cli(capsys, "inspect", str(rec))
    assert code == 0 and "ground truth" in stdout and "battery.current" in stdout
    truth_path(rec).write_text('{"format": "other"}')
    code, _, err = run_cli(capsys, "inspect", str(rec))
    assert code == 2 and "not a faultbed ground truth" in err
