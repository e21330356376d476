"""The fault schedule: which faults act at each sample, through which effects, and the label.

One loop turns a mission's faults into what the simulator reads and what a recording
labels; :func:`~scenarios.mission.simulate` and the environment
(:class:`~scenarios.env.ScenarioEnv`) both step through it. For each sample at time
``t`` the effects are reset, every fault with ``level = fault.intensity(t) > 0``
applies itself, the physics step runs under those effects, and the observation-only
effects (frozen channels) transform the row it returns.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any, Protocol

import numpy as np
from faultbed.scenarios.faults.profiles import TIME_EPS
from faultbed.sim.effects import Effects
from faultbed.sim.observation import FreezeChannels


class Fault(Protocol):
    """What the schedule needs from a fault (see ``scenarios/faults``)."""

    name: str
    kind: str

    def intensity(self, t: float) -> float: ...

    def apply(self, effects: Any, level: float) -> None: ...

    def window(self) -> dict: ...


class FaultSchedule:
    """The faults of one run, applied sample by sample.

    Parameters
    ----------
    faults : iterable of Fault
        Objects following the fault protocol; none for a nominal run.

    Attributes
    ----------
    faults : tuple of Fault
        The faults, in the order they apply (and are named in a label).
    names : tuple of str
        Their names.
    effects : Effects
        The hooks the faults write into; the physics step reads them.
    active : ndarray of bool
        Which faults acted on the last sample (aligned with ``faults``).

    Examples
    --------
    >>> from faultbed.scenarios.faults import make_fault
    >>> f = make_fault("power_drain", start=0.02, duration=0.02,
    ...                parameters={"resistance_ohm": 10.0})
    >>> s = FaultSchedule([f])
    >>> [s.apply(t) for t in (0.0, 0.02, 0.04)]
    [(), ('power_drain',), ()]
    >>> s.apply(0.02); s.effects.parasitic_conductance, s.active.tolist()
    ('power_drain',)
    (0.1, [True])
    """

    def __init__(self, faults: Iterable[Fault] = (), *, live: bool = False):
        self.faults = tuple(faults)
        self.names = tuple(f.name for f in self.faults)
        self.effects = Effects()
        self.active = np.zeros(len(self.faults), dtype=bool)
        self._freeze = FreezeChannels()
        # live: faults may be added while it runs (ScenarioEnv.inject), so every row goes
        # through the freeze transform, which must have seen the row before a freeze.
        self._live = live
        self._until: dict[int, float] = {}

    def add(self, fault: Fault) -> None:
        """Add a fault while the run goes on (a live schedule's; its name must be new).

        Raises
        ------
        ValueError
            For a name already in the schedule, or a schedule not made ``live``.
        """
        if not self._live:
            raise ValueError("add: this schedule was not made live (FaultSchedule(live=True))")
        if fault.name in self.names:
            raise ValueError(f"name: a fault named {fault.name!r} is already in the schedule")
        self.faults = (*self.faults, fault)
        self.names = (*self.names, fault.name)
        self.active = np.append(self.active, False)

    def stop(self, name: str, t: float) -> None:
        """End the fault ``name`` at time ``t`` (s): it acts on no sample from ``t`` on."""
        i = self.names.index(name)
        self._until[i] = min(float(t), self._until.get(i, float("inf")))

    def apply(self, t: float) -> tuple[str, ...]:
        """Write the faults acting at time ``t`` (s) into :attr:`effects`; their names.

        An empty tuple means the sample is nominal (label 0).
        """
        if not self.faults:
            return ()
        effects = self.effects
        effects.reset()
        active = self.active
        names = []
        until = self._until
        for i, f in enumerate(self.faults):
            level = float(f.intensity(t))
            if until and i in until and t >= until[i] - TIME_EPS:
                level = 0.0
            on = level > 0.0
            active[i] = on
            if on:
                f.apply(effects, level)
                names.append(f.name)
        return tuple(names)

    def observe(self, row: np.ndarray) -> np.ndarray:
        """Apply the observation-only effects to the row just simulated (in place)."""
        if not self.faults and not self._live:
            return row  # the effects stay neutral
        return self._freeze(row, self.effects.frozen_channels)

    def sample(
        self,
        t: float,
        physics: Callable[[Effects, np.ndarray | None], np.ndarray],
        out: np.ndarray | None = None,
    ) -> tuple[np.ndarray, tuple[str, ...]]:
        """One sample: :meth:`apply`, ``physics(effects, out)``, then :meth:`observe`.

        Returns the channel row and the names of the faults that acted.
        """
        active = self.apply(t)
        row = self.observe(physics(self.effects, out))
        return row, active


def label_of(active: tuple[str, ...]) -> tuple[int, str]:
    """The recording's ``label`` and ``fault`` entries for the faults that acted.

    >>> label_of(()), label_of(("overload", "power_drain"))
    ((0, ''), (1, 'overload+power_drain'))
    """
    return (1, "+".join(active)) if active else (0, "")
