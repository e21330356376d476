"""faultbed: a simulated fault-injection testbed for four-wheeled mobile robots, and the
online Teacher-Student fault detector trained and tested on it.

The public API, in one place (names are imported on first use, so ``import faultbed``
stays cheap and the online runtime never pulls in torch)::

    import faultbed

    scenario = faultbed.load_scenario("power_drain")       # a built-in name or a .toml path
    rec = scenario.simulate(seed=0)                         # a Recording with labels
    twin = scenario.twin().simulate(seed=0)                 # the same mission, no fault
    teacher = faultbed.make_teacher("residual", rec.channels).fit([twin.data], seed=0)
    scores = teacher.score(rec.data)                        # one score per 50 Hz step
    print(faultbed.vus_pr(rec.label, scores, window=100))

The README's "Python API" runs the whole chain (Teacher, Student, online detector).

The subpackages are the folders of the source tree: :mod:`faultbed.sim` (physics and
sensors), :mod:`faultbed.scenarios` (missions, faults, recordings), :mod:`faultbed.models`
(Teachers, the Student), :mod:`faultbed.detector` (online runtime, evaluation, pipeline,
command line).
"""

from __future__ import annotations

import importlib
from importlib.metadata import PackageNotFoundError, version
from typing import Any

from faultbed import _source

_source.install()

try:
    __version__ = version("faultbed")
except PackageNotFoundError:  # pragma: no cover - running from an uninstalled tree
    __version__ = "0+unknown"

# public name -> the module that defines it (one place; tests/test_api.py checks each)
_API: dict[str, str] = {
    # scenarios: what happens in a mission
    "load_scenario": "faultbed.scenarios.schema",
    "list_scenarios": "faultbed.scenarios.schema",
    "Scenario": "faultbed.scenarios.schema",
    "MissionSpec": "faultbed.scenarios.mission",
    "simulate": "faultbed.scenarios.mission",
    "Recording": "faultbed.scenarios.recording",
    "Fault": "faultbed.scenarios.faults",
    "register_fault": "faultbed.scenarios.faults",
    "make_fault": "faultbed.scenarios.faults",
    "fault_kinds": "faultbed.scenarios.faults",
    "FaultSchedule": "faultbed.scenarios.schedule",
    # environments: drive the robot with your own controller
    "ScenarioEnv": "faultbed.scenarios.env",
    "RobotEnv": "faultbed.sim.env",
    # models: Teachers and the Student
    "make_teacher": "faultbed.models.teacher",
    "distill": "faultbed.models.distill",
    "load_teacher": "faultbed.models.teacher",
    "register_teacher": "faultbed.models.teacher",
    "teacher_kinds": "faultbed.models.teacher",
    "Student": "faultbed.models.student",
    "StudentConfig": "faultbed.models.student",
    # detector: online runtime and evaluation
    "OnlineDetector": "faultbed.detector.online.detector",
    "make_strategy": "faultbed.detector.online.strategies",
    "vus_pr": "faultbed.detector.evaluation.vus",
}

__all__ = ["__version__", *sorted(_API)]


def __getattr__(name: str) -> Any:
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'faultbed' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_API))
