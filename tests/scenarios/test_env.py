"""ScenarioEnv: the scenario's faults through the same schedule as simulate, labels and
active faults beside the observation, truncation at the time limit."""

from __future__ import annotations

import dm_env
import numpy as np
import pytest
from faultbed.scenarios.env import ScenarioEnv
from faultbed.scenarios.schema import load_scenario, parse_scenario
from faultbed.sim.channels import CHANNEL_INDEX

# 12 s on a waypoint square with pedestrians: a ramped GNSS offset, a gyro freeze and an
# intermittent drain overlapping, so labels, fault names and frozen rows all matter.
DOC = {
    "mission": {
        "duration_s": 12.0,
        "waypoints": [[8.0, 0.0], [8.0, 6.0], [0.0, 6.0]],
        "pedestrian_rate_per_min": 6.0,
        "terrain_size_m": 40.0,
    },
    "faults": [
        {
            "kind": "gnss_multipath",
            "start": 2.0,
            "duration": 6.0,
            "profile": "ramp",
            "ramp_s": 3.0,
            "parameters": {"offset_m": [5.0, -3.0, 1.0]},
        },
        {"kind": "sensor_freeze", "target": "imu.gyro.*", "start": 4.0, "duration": 3.0},
        {
            "kind": "power_drain",
            "start": 6.0,
            "duration": 4.0,
            "profile": "intermittent",
            "period_s": 1.0,
            "duty": 0.5,
            "parameters": {"resistance_ohm": 8.0},
        },
    ],
}
SEED = 4


@pytest.fixture(scope="module")
def scenario():
    return parse_scenario(DOC, name="env_demo", source="env_demo.toml")


@pytest.fixture(scope="module")
def recording(scenario):
    return scenario.simulate(SEED)


def _episode(env, controller):
    ts = env.reset()
    steps = [ts]
    while not ts.last():
        ts = env.step(controller(env))
        steps.append(ts)
    return steps


@pytest.mark.exact
def test_driven_by_the_mission_follower_it_is_the_recording(scenario, recording):
    env = ScenarioEnv(scenario, seed=SEED)
    steps = _episode(env, lambda e: e.mission_command())
    assert steps[0].first() and np.isnan(steps[0].observation["channels"]).all()
    rows = np.array([ts.observation["channels"] for ts in steps[1:]])
    assert rows.shape == recording.data.shape
    assert rows.tobytes() == recording.data.tobytes()
    labels = np.array([int(ts.observation["label"]) for ts in steps[1:]])
    assert np.array_equal(labels, recording.label)
    names = [
        "+".join(n for n, on in zip(env.fault_names, ts.observation["active"], strict=True) if on)
        for ts in steps[1:]
    ]
    assert names == list(recording.fault)
    # the gyro really froze: the schedule's observation transform ran
    gz = recording.channel("imu.gyro.z")
    k = int(4.0 * 50)
    assert (gz[k : k + 150] == gz[k - 1]).all() and gz[k + 150] != gz[k - 1]


def test_last_step_is_a_truncation_and_the_next_restarts(scenario):
    env = ScenarioEnv(scenario, seed=SEED, duration_s=1.0)
    steps = _episode(env, lambda e: (0.0, 0.0))
    assert len(steps) == 1 + env.n_steps == 51
    last = steps[-1]
    assert last.step_type == dm_env.StepType.LAST and last.discount == 1.0
    assert all(ts.mid() and ts.discount == 1.0 for ts in steps[1:-1])
    assert env.step((0.0, 0.0)).first()


def test_labels_and_active_faults_follow_the_windows_under_any_controller(scenario):
    env = ScenarioEnv(scenario, seed=SEED)
    spec = env.observation_spec()
    steps = _episode(env, lambda e: (0.6, 0.3))  # a trivial controller: drive a circle
    for ts in steps:
        for key, s in spec.items():
            s.validate(ts.observation[key])
    t = np.arange(env.n_steps) / 50.0
    active = np.array([ts.observation["active"] for ts in steps[1:]])
    for i, f in enumerate(env.schedule.faults):
        expected = np.array([f.intensity(tk) > 0.0 for tk in t])
        assert np.array_equal(active[:, i], expected), f.name
        assert expected.any() and not expected.all()
    labels = np.array([int(ts.observation["label"]) for ts in steps[1:]])
    assert np.array_equal(labels, active.any(axis=1).astype(int))
    assert env.fault_names == ("gnss_multipath", "sensor_freeze", "power_drain")
    # the agent drove: the command channel is the action, not the follower's
    assert steps[-1].observation["channels"][CHANNEL_INDEX["cmd.v"]] == 0.6


def test_each_reset_is_the_next_seed(scenario):
    env = ScenarioEnv(scenario, seed=SEED, duration_s=0.5)
    first = _episode(env, lambda e: e.mission_command())
    second = _episode(env, lambda e: e.mission_command())
    again = _episode(ScenarioEnv(scenario, seed=SEED + 1, duration_s=0.5), lambda e: (0, 0))
    rows = [np.array([ts.observation["pose"] for ts in s]) for s in (first, second, again)]
    assert not np.array_equal(rows[0], rows[1])
    assert np.array_equal(rows[1][0], rows[2][0])  # same world and start state


def test_bad_input_is_named(scenario):
    with pytest.raises(ValueError, match=r"no mission"):
        ScenarioEnv(scenario, mission="nope")
    with pytest.raises(ValueError, match=r"seed"):
        ScenarioEnv(scenario, seed=-1)
    with pytest.raises(ValueError, match=r"unknown scenario .not-a-scenario."):
        ScenarioEnv("not-a-scenario")
    with pytest.raises(ValueError, match=r"duration"):
        ScenarioEnv(scenario, duration_s=-1.0)
    with pytest.raises(ValueError, match=r"mission_command"):
        ScenarioEnv(scenario).mission_command()
    env = ScenarioEnv("power_drain", duration_s=1.0)
    env.reset()
    with pytest.raises(ValueError, match=r"action"):
        env.step((1.0, float("inf")))


# -- faults at run time ----------------------------------------------------------------
def _drive(env, actions):
    """Run an episode; ``actions[k]`` (a callable of env) runs before step k."""
    ts, rows, labels, active = env.reset(), [], [], []
    k = 0
    while not ts.last():
        if k in actions:
            actions[k](env)
        ts = env.step(env.mission_command())
        rows.append(ts.observation["channels"].copy())
        labels.append(int(ts.observation["label"]))
        active.append(env.active_faults)
        k += 1
    return np.array(rows), np.array(labels), active


@pytest.mark.exact
def test_an_injected_and_cleared_fault_is_the_file_fault_sample_for_sample():
    env = ScenarioEnv("nominal", seed=5, duration_s=8.0)
    rows, labels, active = _drive(
        env,
        {
            100: lambda e: e.inject("overload", duration=2.0, mass_kg=30.0),
            150: lambda e: e.inject("sensor_freeze", target="imu.gyro.*", name="frz"),
            250: lambda e: e.clear("frz"),
        },
    )
    same = (
        load_scenario("nominal")
        .with_duration(8.0)
        .with_faults(
            [
                "overload:start=2,duration=2,mass_kg=30",
                "sensor_freeze:start=3,duration=2,target=imu.gyro.*,name=frz",
            ]
        )
        .simulate(5)
    )
    assert rows.tobytes() == same.data.tobytes()
    assert np.array_equal(labels, same.label)
    assert active[99] == () and active[100] == ("overload",)
    assert active[199] == ("overload", "frz") and active[200] == ("frz",)
    assert active[249] == ("frz",) and active[250] == ()
    assert env.fault_names == ("overload", "frz")
    assert env.observation_spec()["active"].shape == (2,)
    # the next episode is the scenario's own again
    env.reset()
    assert env.fault_names == () and env.observation_spec()["active"].shape == (0,)


def test_run_time_fault_errors_are_one_line_naming_the_field():
    env = ScenarioEnv("nominal", seed=1, duration_s=2.0)
    with pytest.raises(ValueError, match=r"^inject: no episode running; call reset\(\) first$"):
        env.inject("overload", mass_kg=1.0)
    env.reset()
    env.step(env.mission_command())
    cases = [
        (dict(kind="overlaod"), "inject: kind: unknown fault kind 'overlaod'"),
        (dict(kind="overload"), "inject: mass_kg: missing"),
        (dict(kind="overload", mass_kg=-2.0), "inject: mass_kg: expected a number > 0"),
        (dict(kind="overload", mass_kg=1.0, duration=5.0), "ends after the episode (2 s)"),
        (dict(kind="sensor_freeze", target="imu.nope.*"), "inject: target: 'imu.nope.*'"),
        (dict(kind="overload", mass_kg=1.0, profile="saw"), "inject: profile"),
    ]
    for kwargs, needle in cases:
        with pytest.raises(ValueError) as err:
            env.inject(**kwargs)
        assert needle in str(err.value) and "\n" not in str(err.value), kwargs
    assert env.inject("overload", mass_kg=1.0) == "overload"
    with pytest.raises(ValueError, match="inject: name: a fault named 'overload' is already"):
        env.inject("overload", mass_kg=2.0)
    with pytest.raises(ValueError, match=r"clear: fault 'overload' is not active \(active now"):
        env.clear("overload")  # injected, but no step has run under it yet
    env.step(env.mission_command())
    env.clear("overload")
    with pytest.raises(ValueError, match="clear: fault 'power_drain' is not active"):
        env.clear("power_drain")
