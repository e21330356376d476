"""Fault kinds: a registry of small classes that act through :class:`faultbed.sim.effects.Effects`.

Every module in this package is imported here, so a new kind is one new file with a
class decorated by :func:`register_fault`; nothing else needs editing. A kind defined
elsewhere registers itself the same way as soon as its module is imported. Two ways
have such modules imported here, so that the command line knows their kinds too:

- the environment variable ``FAULTBED_FAULT_MODULES``: comma-separated entries, each a
  module name importable from ``sys.path`` (``my_pkg.faults``) or the path of a Python
  file (``./cargo_shift.py``; an entry with a ``/`` or ending in ``.py``, relative to
  the current directory);
- installed packages: every entry point of the group ``faultbed.faults``
  (:data:`ENTRY_POINT_GROUP`) is loaded, so ``pip install`` of a package declaring
  ``[project.entry-points."faultbed.faults"] cargo = "my_pkg.faults"`` is enough.

A module that cannot be loaded is a one-line ``ValueError`` naming the entry.

Examples
--------
>>> sorted(fault_kinds())[:3]
['battery_ageing', 'bearing_drag', 'command_delay']
"""

from __future__ import annotations

import importlib
import importlib.metadata
import importlib.util
import os
import pkgutil
import sys
from pathlib import Path

from faultbed.scenarios.faults.base import (
    Fault,
    Param,
    fault_class,
    fault_kinds,
    make_fault,
    param,
    register_fault,
)
from faultbed.scenarios.faults.profiles import (
    PROFILES,
    TIME_EPS,
    Abrupt,
    Intermittent,
    Profile,
    Ramp,
    make_profile,
)

for _info in pkgutil.iter_modules(__path__):
    if _info.name not in ("base", "profiles"):
        importlib.import_module(f"{__name__}.{_info.name}")


ENTRY_POINT_GROUP = "faultbed.faults"


def _is_path(entry: str) -> bool:
    return "/" in entry or os.sep in entry or entry.endswith(".py")


def _import_file(entry: str) -> None:
    """Import a Python file as the module named by its stem (registering its kinds)."""
    path = Path(entry).expanduser()
    where = f"FAULTBED_FAULT_MODULES: {entry}"
    if not path.is_file():
        raise ValueError(f"{where}: no such Python file")
    name = path.stem
    if not name.isidentifier():
        raise ValueError(f"{where}: the file name must be a Python identifier plus '.py'")
    old = sys.modules.get(name)
    if old is not None:
        if Path(getattr(old, "__file__", "") or "").resolve() == path.resolve():
            return  # already imported (a worker process, a second call)
        raise ValueError(f"{where}: a module named {name!r} is already imported from elsewhere")
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise ValueError(f"{where}: cannot be imported as a Python module")
    module = importlib.util.module_from_spec(spec)
    # Registered before it runs: dataclasses and pickling look the module up by name.
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        sys.modules.pop(name, None)
        raise


def _import_user_modules(spec: str) -> None:
    """Import every entry of a ``FAULTBED_FAULT_MODULES`` value (names or file paths)."""
    for entry in (m.strip() for m in spec.split(",")):
        if not entry:
            continue
        try:
            if _is_path(entry):
                _import_file(entry)
            else:
                importlib.import_module(entry)
        except ValueError as exc:
            if str(exc).startswith("FAULTBED_FAULT_MODULES"):
                raise
            raise ValueError(f"FAULTBED_FAULT_MODULES: {entry}: {exc}") from None
        except ImportError as exc:
            hint = ""
            if Path(f"{entry}.py").is_file():
                hint = f"; a file in this folder is given by its path, ./{entry}.py"
            raise ValueError(
                f"FAULTBED_FAULT_MODULES: cannot import fault module {entry!r} ({exc}{hint})"
            ) from None
        except Exception as exc:
            # A user's module failing as it runs is still one line, naming the entry.
            raise ValueError(
                f"FAULTBED_FAULT_MODULES: {entry}: failed while importing "
                f"({type(exc).__name__}: {exc})"
            ) from None


def _load_entry_points(group: str = ENTRY_POINT_GROUP) -> None:
    """Load every installed entry point of ``group`` (each a module or an object in one)."""
    for ep in importlib.metadata.entry_points(group=group):
        try:
            ep.load()
        except Exception as exc:
            dist = getattr(ep.dist, "name", None) or "an installed package"
            raise ValueError(
                f"entry point {group}:{ep.name} = {ep.value!r} (from {dist}): "
                f"cannot be loaded ({type(exc).__name__}: {exc})"
            ) from None


_load_entry_points()
_import_user_modules(os.environ.get("FAULTBED_FAULT_MODULES", ""))

__all__ = [
    "ENTRY_POINT_GROUP",
    "PROFILES",
    "TIME_EPS",
    "Abrupt",
    "Fault",
    "Intermittent",
    "Param",
    "Profile",
    "Ramp",
    "fault_class",
    "fault_kinds",
    "make_fault",
    "make_profile",
    "param",
    "register_fault",
]
