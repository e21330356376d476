"""A ``dm_env`` environment: drive the simulated robot with your own controller.

The action is the (v, w) command the robot's wheel driver follows; the observation
is the 50 Hz channel row (``faultbed.sim.channels.CHANNELS`` order; GNSS position, speed and
course are NaN without a fix), plus the true planar pose for controllers that need
ground truth. :meth:`RobotEnv.reset` settles the robot and takes no sample: its
observation has the pose and a channel row of NaN. Each step then takes one sample
under the action, so an episode of ``duration_s`` seconds has ``round(50 * duration_s)``
steps and ends at the time limit as a *truncation* (discount 1: the robot could go
on). The reward is the forward distance driven in the step (m), a neutral default
for quick experiments.

This is the bare robot with one fixed :class:`~sim.effects.Effects`; to run a
scenario, with its faults, labels and active faults, use
``faultbed.scenarios.env.ScenarioEnv``.

Examples
--------
>>> import numpy as np
>>> env = RobotEnv(duration_s=0.1, seed=0)
>>> ts = env.reset()
>>> ts.first(), ts.observation["channels"].shape
(True, (47,))
>>> while not ts.last():
...     ts = env.step(np.array([0.5, 0.0]))
>>> ts.discount, ts.observation["pose"].shape
(1.0, (3,))
"""

from __future__ import annotations

from typing import Any

import dm_env
import numpy as np
from dm_env import specs
from faultbed.sim.channels import CHANNELS
from faultbed.sim.effects import Effects
from faultbed.sim.observation import FreezeChannels
from faultbed.sim.simulator import SimConfig, SimStreams, Simulator
from faultbed.sim.terrain import TerrainParams

from faultbed.clock import SAMPLE_PERIOD_S

MAX_V = 2.0  # m/s
MAX_W = 2.0  # rad/s


class RobotEnv(dm_env.Environment):
    """The delivery robot as a ``dm_env.Environment``.

    Parameters
    ----------
    config : SimConfig, optional
        World and robot; default: a gentle 60 m terrain with a 10 kg payload.
    seed : int
        Seed of the first episode (:meth:`SimStreams.from_seed
        <sim.simulator.SimStreams.from_seed>`); each reset uses the next seed.
    duration_s : float
        Episode length in seconds.
    effects : Effects, optional
        Hooks applied at every step (e.g. to try a fault by hand); neutral by default.

    Subclasses change what an episode is by overriding :meth:`_start` (a new
    simulator for a seed) and :meth:`_sample` (one sample under a command).
    """

    def __init__(
        self,
        config: SimConfig | None = None,
        seed: int = 0,
        duration_s: float = 60.0,
        effects: Effects | None = None,
    ):
        if not duration_s > 0:
            raise ValueError(f"duration_s: expected a positive number, got {duration_s!r}")
        self.config = config or SimConfig(terrain=TerrainParams(size_m=60.0, slope_deg=2.0))
        self._seed = int(seed)
        self._n = max(1, round(duration_s / SAMPLE_PERIOD_S))
        self.effects = effects if effects is not None else Effects()
        self.sim: Simulator | None = None
        self._freeze = FreezeChannels()
        self._k = 0
        self._reset_next = True

    # -- what an episode is (overridden by subclasses) -----------------------------
    def _start(self, seed: int) -> Simulator:
        """A fresh simulator for the episode with ``seed``."""
        self._freeze = FreezeChannels()
        return Simulator(self.config, SimStreams.from_seed(seed))

    def _sample(self, v: float, w: float) -> np.ndarray:
        """Sample number ``self._k`` under the command (v, w): its channel row."""
        return self._freeze(self.sim.step(v, w, self.effects), self.effects.frozen_channels)

    # -- dm_env ---------------------------------------------------------------------
    @property
    def n_steps(self) -> int:
        """Steps in an episode (the last is a truncation)."""
        return self._n

    def reset(self) -> dm_env.TimeStep:
        """Start a new episode on a fresh world (seed, seed + 1, ...)."""
        self.sim = self._start(self._seed)
        self._seed += 1
        self._k = 0
        self._reset_next = False
        row = np.full(len(CHANNELS), np.nan)
        return dm_env.restart(self._observation(row))

    def step(self, action: Any) -> dm_env.TimeStep:
        """Apply the (v, w) command for one 20 ms sample (clipped to the action spec)."""
        if self._reset_next or self.sim is None:
            return self.reset()
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (2,) or not np.all(np.isfinite(a)):
            raise ValueError(f"action: expected 2 finite values (v, w), got {action!r}")
        v = float(np.clip(a[0], -MAX_V, MAX_V))
        w = float(np.clip(a[1], -MAX_W, MAX_W))
        x0, y0, yaw0 = self.sim.pose()
        row = self._sample(v, w)
        x1, y1, _ = self.sim.pose()
        reward = (x1 - x0) * np.cos(yaw0) + (y1 - y0) * np.sin(yaw0)
        self._k += 1
        obs = self._observation(row)
        if self._k >= self._n:
            self._reset_next = True
            return dm_env.truncation(reward=float(reward), observation=obs)
        return dm_env.transition(reward=float(reward), observation=obs)

    def _observation(self, row: np.ndarray) -> dict[str, np.ndarray]:
        return {"channels": row, "pose": np.array(self.sim.pose(), dtype=np.float64)}

    def observation_spec(self) -> dict[str, specs.Array]:
        """``channels`` (47 channel values) and ``pose`` (east, north, yaw)."""
        return {
            "channels": specs.Array((len(CHANNELS),), np.float64, name="channels"),
            "pose": specs.Array((3,), np.float64, name="pose"),
        }

    def action_spec(self) -> specs.BoundedArray:
        """(v, w): forward speed (m/s) and yaw rate (rad/s)."""
        return specs.BoundedArray(
            (2,), np.float64, minimum=[-MAX_V, -MAX_W], maximum=[MAX_V, MAX_W], name="command"
        )
