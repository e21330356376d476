"""What happens in a mission: routes, disturbances, faults, labels and recordings.

The public API, in one place::

    from faultbed.scenarios import load_scenario
    scenario = load_scenario("power_drain")        # or a path to a .toml file
    rec = scenario.simulate(seed=0)                # a Recording, with labels
    twin = scenario.twin().simulate(seed=0)        # the same mission, no fault
"""

from __future__ import annotations

from faultbed.scenarios.faults import Fault, fault_kinds, make_fault, register_fault
from faultbed.scenarios.mission import MissionSpec, simulate
from faultbed.scenarios.recording import Recording
from faultbed.scenarios.schedule import FaultSchedule
from faultbed.scenarios.schema import Scenario, ScenarioMission, list_scenarios, load_scenario

__all__ = [
    "Fault",
    "FaultSchedule",
    "MissionSpec",
    "Recording",
    "Scenario",
    "ScenarioMission",
    "fault_kinds",
    "list_scenarios",
    "load_scenario",
    "make_fault",
    "register_fault",
    "simulate",
]
