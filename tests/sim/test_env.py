"""The bare dm_env environment: specs, constant action, truncation, a fixed effect."""

from __future__ import annotations

import dm_env
import numpy as np
import pytest
from faultbed.sim.channels import CHANNEL_INDEX, CHANNELS
from faultbed.sim.effects import Effects
from faultbed.sim.env import RobotEnv
from faultbed.sim.simulator import SimConfig
from faultbed.sim.terrain import TerrainParams


def test_constant_action_gives_observations_matching_the_spec():
    cfg = SimConfig(terrain=TerrainParams(size_m=40, slope_deg=0, bumps=0), flat=True)
    env = RobotEnv(cfg, seed=1, duration_s=3.0)
    spec = env.observation_spec()
    assert spec["channels"].shape == (len(CHANNELS),)
    aspec = env.action_spec()
    assert aspec.shape == (2,)
    ts = env.reset()
    assert ts.first() and np.isnan(ts.observation["channels"]).all()  # no sample yet
    total = 0.0
    for _ in range(150):
        ts = env.step(np.array([1.0, 0.0]))
        for key, s in spec.items():
            s.validate(ts.observation[key])
        total += ts.reward
    assert ts.last() and ts.step_type == dm_env.StepType.LAST and ts.discount == 1.0
    obs = ts.observation["channels"]
    assert obs[CHANNEL_INDEX["cmd.v"]] == 1.0
    assert obs[CHANNEL_INDEX["odom.v"]] == pytest.approx(1.0, abs=0.15)
    assert 1.5 < total < 3.0  # about 2.4 m in 3 s with the acceleration ramp
    assert env.step(np.array([0.0, 0.0])).first()  # a step after the end restarts


def test_bad_action_is_refused():
    env = RobotEnv(seed=0, duration_s=1.0)
    env.reset()
    with pytest.raises(ValueError, match=r"action"):
        env.step(np.array([np.nan, 0.0]))


def test_a_fixed_effect_acts_including_a_frozen_channel():
    cfg = SimConfig(terrain=TerrainParams(size_m=40, slope_deg=0, bumps=0), flat=True)
    effects = Effects()
    effects.frozen_channels.add("battery.voltage")
    env = RobotEnv(cfg, seed=2, duration_s=1.0, effects=effects)
    env.reset()
    rows = [env.step((1.0, 0.0)).observation["channels"] for _ in range(env.n_steps)]
    volts = np.array([r[CHANNEL_INDEX["battery.voltage"]] for r in rows])
    amps = np.array([r[CHANNEL_INDEX["battery.current"]] for r in rows])
    assert (volts == volts[0]).all() and np.ptp(amps) > 0.5  # held while the load moves
