"""Fault kinds: a registry of small classes that act through :class:`sim.effects.Effects`.

Every module in this package is imported here, so a new kind is one new file with a
class decorated by :func:`register_fault`; nothing else needs editing. A kind defined
elsewhere registers itself the same way as soon as its module is imported; the
environment variable ``FAULTBED_FAULT_MODULES`` (comma-separated module names on
``sys.path``) has them imported here, so that the command line knows them too.

Examples
--------
>>> sorted(fault_kinds())[:3]
['battery_ageing', 'bearing_drag', 'encoder_dropout']
"""

from __future__ import annotations

import importlib
import os
import pkgutil

from scenarios.faults.base import (
    Fault,
    Param,
    fault_class,
    fault_kinds,
    make_fault,
    param,
    register_fault,
)
from scenarios.faults.profiles import (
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


def _import_user_modules(spec: str) -> None:
    for module in (m.strip() for m in spec.split(",")):
        if not module:
            continue
        try:
            importlib.import_module(module)
        except ImportError as exc:
            raise ValueError(
                f"FAULTBED_FAULT_MODULES: cannot import fault module {module!r} ({exc})"
            ) from None


_import_user_modules(os.environ.get("FAULTBED_FAULT_MODULES", ""))

__all__ = [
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
