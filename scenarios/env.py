"""A ``dm_env`` environment that runs a scenario: its world, its faults, its labels.

:class:`ScenarioEnv` sets a mission up exactly as :func:`~scenarios.mission.simulate`
does (terrain, start state, route and pedestrians from the same seed), but the agent
drives: each step's (v, w) action replaces the mission's waypoint follower. The
scenario's faults act through the same :class:`~scenarios.schedule.FaultSchedule`
as in ``simulate``, so when the agent sends the follower's own commands
(:meth:`ScenarioEnv.mission_command`) the channel rows and labels are the
recording's, byte for byte.

The observation holds, beside the channel row and the true pose, the ground truth a
recording carries: ``label`` (1 while any fault acts) and ``active`` (which of the
scenario's faults act, aligned with :attr:`ScenarioEnv.fault_names`). A controller
under test should not read them; an evaluation does. The episode ends at the
mission's duration as a truncation.

Examples
--------
>>> env = ScenarioEnv("power_drain", seed=3, duration_s=2.0)
>>> env.fault_names, env.n_steps
(('power_drain',), 100)
>>> ts = env.reset()
>>> while not ts.last():
...     ts = env.step(env.mission_command())
>>> ts.step_type.name, ts.discount, int(ts.observation["label"]), env.active_faults
('LAST', 1.0, 0, ())
"""

from __future__ import annotations

from functools import partial
from pathlib import Path

import numpy as np
from dm_env import specs
from faultbed.scenarios.mission import MissionRun
from faultbed.scenarios.recording import time_base
from faultbed.scenarios.schedule import FaultSchedule
from faultbed.scenarios.schema import Scenario, ScenarioMission, load_scenario
from faultbed.sim.env import RobotEnv
from faultbed.sim.simulator import Simulator


class ScenarioEnv(RobotEnv):
    """One mission of a scenario as a ``dm_env.Environment``, the agent driving.

    Parameters
    ----------
    scenario : str, Path or Scenario
        A built-in scenario name, a ``.toml`` path, or a loaded :class:`Scenario`.
    seed : int
        Scenario seed of the first episode (the mission adds its seed offset, as
        ``scenario.simulate(seed)`` does); each reset uses the next seed.
    mission : int, str or None
        Which mission of a multi-mission scenario (index or name).
    duration_s : float, optional
        Override the mission's duration; fault windows are rescaled as by
        ``faultbed generate --duration``.

    Attributes
    ----------
    run : MissionRun
        The current episode's mission (simulator, follower, pedestrians).
    schedule : FaultSchedule
        The current episode's faults.
    """

    def __init__(
        self,
        scenario: str | Path | Scenario,
        seed: int = 0,
        mission: int | str | None = None,
        duration_s: float | None = None,
    ):
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise ValueError(f"seed: expected a non-negative integer, got {seed!r}")
        sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        if duration_s is not None:
            sc = sc.with_duration(duration_s)
        self.scenario = sc
        self.mission: ScenarioMission = sc.get(mission)
        spec = self.mission.spec
        super().__init__(seed=seed, duration_s=spec.duration_s)
        self._n = spec.n_samples  # the recording's sample count
        self._t = time_base(self._n)  # the recording's sample times
        self.run: MissionRun | None = None
        self.schedule = FaultSchedule(self.mission.faults)
        self._active: tuple[str, ...] = ()

    @property
    def fault_names(self) -> tuple[str, ...]:
        """Names of the scenario's faults, the order of the ``active`` observation."""
        return self.schedule.names

    @property
    def active_faults(self) -> tuple[str, ...]:
        """Names of the faults that acted on the last sample (none after a reset)."""
        return self._active

    def mission_command(self) -> np.ndarray:
        """The mission's waypoint follower's (v, w) for the robot's state now.

        Sending it as the action reproduces ``scenario.simulate(seed)``.
        """
        if self.run is None:
            raise ValueError("mission_command: call reset() first")
        return np.array(self.run.command(), dtype=np.float64)

    def _start(self, seed: int) -> Simulator:
        self.run = MissionRun(self.mission.spec, self.mission.seed(seed))
        self.config = self.run.config  # this episode's world and robot
        self.schedule = FaultSchedule(self.mission.faults)
        self._active = ()
        return self.run.sim

    def _sample(self, v: float, w: float) -> np.ndarray:
        row, self._active = self.schedule.sample(
            float(self._t[self._k]), partial(self.sim.step, v, w)
        )
        return row

    def _observation(self, row: np.ndarray) -> dict[str, np.ndarray]:
        obs = super()._observation(row)
        obs["label"] = np.array(1 if self._active else 0, dtype=np.int8)
        obs["active"] = self.schedule.active.copy()
        return obs

    def observation_spec(self) -> dict[str, specs.Array]:
        """``channels``, ``pose``, ``label`` (0/1) and ``active`` (one bool per fault)."""
        out = super().observation_spec()
        out["label"] = specs.BoundedArray((), np.int8, 0, 1, name="label")
        out["active"] = specs.Array((len(self.fault_names),), bool, name="active")
        return out
