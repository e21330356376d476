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

Faults can also start and end at run time (:meth:`ScenarioEnv.inject`,
:meth:`ScenarioEnv.clear`); an injected fault is the one a scenario file would declare
from the next sample on, so the rows are those of that file's recording. It joins
:attr:`~ScenarioEnv.fault_names` and ``active`` (whose length, and
:meth:`~ScenarioEnv.observation_spec`, grow with it) until the next reset.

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
>>> ts = env.reset()
>>> env.inject("overload", mass_kg=25.0, duration=1.0)
'overload'
>>> ts = env.step(env.mission_command())
>>> int(ts.observation["label"]), env.active_faults, env.fault_names
(1, ('overload',), ('power_drain', 'overload'))
>>> env.clear("overload"); ts = env.step(env.mission_command())
>>> env.active_faults
()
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

from faultbed.clock import SAMPLES_PER_S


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
        self.schedule = FaultSchedule(self.mission.faults, live=True)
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
        # Faults injected in the last episode do not carry over: each starts as the file.
        self.schedule = FaultSchedule(self.mission.faults, live=True)
        self._active = ()
        return self.run.sim

    # -- faults at run time -------------------------------------------------------------
    def _next_time(self, what: str) -> float:
        if self.run is None or self._reset_next:
            raise ValueError(f"{what}: no episode running; call reset() first")
        return float(self._t[self._k])

    def inject(
        self,
        kind: str,
        *,
        duration: float | None = None,
        name: str | None = None,
        target: str | None = None,
        profile: str = "abrupt",
        ramp_s: float | None = None,
        period_s: float | None = None,
        duty: float | None = None,
        **parameters: float | list[float] | bool,
    ) -> str:
        """Start a fault at the next step, as PX4's ``failure`` command does.

        The fault is the one a scenario file would declare with ``start`` the time of
        the next sample and ``duration`` (default: to the end of the episode): the
        same channels, labels and ``active`` entries, sample for sample. It lasts for
        this episode only; :meth:`reset` returns to the scenario's own faults.

        Parameters
        ----------
        kind : str
            A registered fault kind (``faultbed scenarios kinds``); every kind has a
            run-time form, because a fault acts only through the per-sample effects.
        duration : float, optional
            Seconds from the next sample.
        name, target, profile, ramp_s, period_s, duty
            As in a scenario file's ``[[faults]]`` table.
        **parameters
            The kind's own parameters (``mass_kg=25``).

        Returns
        -------
        str
            The fault's name (for :meth:`clear`); ``active`` and :attr:`fault_names`
            gain it at the end.

        Raises
        ------
        ValueError
            One line naming the field: an unknown kind or parameter, a value out of
            bounds, a window past the episode's end, a name already used, no episode.
        """
        from faultbed.scenarios.faults import make_fault, make_profile

        t = self._next_time("inject")
        left = self._n / SAMPLES_PER_S - t  # seconds to the episode's end
        if duration is None:
            duration = left
        try:
            fault = make_fault(
                kind,
                start=t,
                duration=duration,
                profile=make_profile(profile, ramp_s=ramp_s, period_s=period_s, duty=duty),
                target=target,
                name=name,
                parameters=parameters,
            )
            if fault.end > t + left + 1e-9:
                raise ValueError(
                    f"duration: {duration:g} s from t = {t:g} s ends after the episode "
                    f"({t + left:g} s)"
                )
            self.schedule.add(fault)
        except ValueError as exc:
            raise ValueError(f"inject: {str(exc).removeprefix('parameters.')}") from None
        return fault.name

    def clear(self, name: str) -> None:
        """End the active fault ``name`` from the next step on (a scenario file's window
        that ends at the next sample).

        Raises
        ------
        ValueError
            When no fault of that name acted on the last sample.
        """
        t = self._next_time("clear")
        if name not in self._active:
            now = ", ".join(self._active) or "none"
            raise ValueError(f"clear: fault {name!r} is not active (active now: {now})")
        self.schedule.stop(name, t)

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
