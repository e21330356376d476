"""Every docstring example of the installed package runs, under its installed name.

pytest's ``--doctest-modules`` would import ``sim/robot.py`` as ``sim.robot`` (the folder
name), a second copy beside ``faultbed.sim.robot`` with its own registries; walking the
import package instead runs each example exactly once, in the module users import.
"""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

SUBPACKAGES = ("faultbed.sim", "faultbed.scenarios", "faultbed.models", "faultbed.detector")


def _modules() -> list[str]:
    names = ["faultbed"]
    top = importlib.import_module("faultbed")
    # the leaf modules beside the subpackages (clock, files, checks, columns, memory);
    # __main__ would run the command line
    names += [
        f"faultbed.{m.name}"
        for m in pkgutil.iter_modules(top.__path__)
        if not m.ispkg and m.name != "__main__"
    ]
    for name in SUBPACKAGES:
        package = importlib.import_module(name)
        names.append(name)
        names += [m.name for m in pkgutil.walk_packages(package.__path__, prefix=f"{name}.")]
    return sorted(names)


MODULES = _modules()


def test_walk_finds_the_whole_tree() -> None:
    # a walk that silently found nothing would make every doctest below vacuous
    assert len(MODULES) > 80
    assert "faultbed.detector.cli.online" in MODULES
    assert {"faultbed.clock", "faultbed.columns", "faultbed.memory"} <= set(MODULES)
    assert "faultbed.scenarios.faults.power_drain" in MODULES


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name: str) -> None:
    module = importlib.import_module(name)
    finder = doctest.DocTestFinder(exclude_empty=True)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)
    for test in finder.find(module, name, globs=dict(vars(module))):
        runner.run(test)
    failed, attempted = runner.summarize(verbose=False)
    assert failed == 0, f"{name}: {failed} of {attempted} docstring examples failed (see above)"
