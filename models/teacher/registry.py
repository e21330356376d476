"""The registry of Teacher kinds: a kind is one class and one registration.

:func:`register_teacher` records a class under a kind name; :func:`make_teacher
<faultbed.models.teacher.make_teacher>`, :func:`load_teacher
<faultbed.models.teacher.load_teacher>`, the ``faultbed teacher`` verbs and the run
config's ``[teacher] kinds`` all read the registry, so a registered kind is usable
everywhere. A kind may be registered by class (a decorator) or by the path
``"module:Class"``, imported only when the kind is first made or loaded: the
built-in kinds are registered that way, so listing them never imports torch.

Kinds from outside the project are found in two places, loaded the first time the
registry is read (:func:`teacher_kinds`, :func:`teacher_class`):

- installed packages: every entry point of the group ``faultbed.teachers``
  (:data:`ENTRY_POINT_GROUP`); its name is the kind and its value the class,
  ``[project.entry-points."faultbed.teachers"] mine = "my_pkg.teachers:MyTeacher"``
  (imported on first use), or a module that registers its kinds when imported;
- the environment variable ``FAULTBED_TEACHER_MODULES`` (:data:`MODULES_VAR`):
  comma-separated module names, each imported (and so registering its kinds).

Examples
--------
>>> teacher_kinds()[:4]
('tspulse', 'pca', 'ensemble', 'residual')
>>> teacher_class("pca").__name__
'PCATeacher'
>>> register_teacher("Bad-Name", object)
Traceback (most recent call last):
...
ValueError: register_teacher: kind must be a lower-case identifier (a-z, 0-9, _), got 'Bad-Name'
"""

from __future__ import annotations

import importlib
import importlib.metadata
import os
import re
from typing import Any, TypeVar

__all__ = [
    "ENTRY_POINT_GROUP",
    "MODULES_VAR",
    "register_teacher",
    "teacher_class",
    "teacher_kinds",
]

ENTRY_POINT_GROUP = "faultbed.teachers"
MODULES_VAR = "FAULTBED_TEACHER_MODULES"

# Kind names appear in manifests, TOML tables and on the command line.
_KIND = re.compile(r"[a-z][a-z0-9_]*\Z")
_PATH = re.compile(r"[A-Za-z_][\w.]*:[A-Za-z_][\w.]*\Z")
# kind -> class, or "module:Class" until first used; in registration order.
_REGISTRY: dict[str, Any] = {}
_PLUGINS = {"loaded": False}
# What every Teacher class must offer (the Teacher protocol, models/teacher/__init__).
_METHODS = ("fit", "score", "save", "load")

T = TypeVar("T", bound=type)


def _where(target: Any) -> str:
    return target if isinstance(target, str) else f"{target.__module__}:{target.__qualname__}"


def _check_class(kind: str, cls: Any) -> None:
    if not isinstance(cls, type):
        raise ValueError(f"register_teacher: {kind!r}: expected a class, got {cls!r}")
    missing = [m for m in _METHODS if not callable(getattr(cls, m, None))]
    if missing:
        raise ValueError(
            f"register_teacher: {cls.__name__} lacks {', '.join(missing)} "
            "(a Teacher has fit, score, save and load)"
        )
    own = cls.__dict__.get("kind")  # its own: a kind inherited from a base is replaced
    if own is not None and own != kind:
        raise ValueError(
            f"register_teacher: {cls.__name__}.kind is {own!r}, registered as {kind!r}"
        )


def register_teacher(kind: str, target: type | str | None = None) -> Any:
    """Register a Teacher class under ``kind``.

    Parameters
    ----------
    kind : str
        The kind's name: a lower-case identifier (``a-z``, ``0-9``, ``_``). It is
        what ``make_teacher``, ``--teacher`` and ``[teacher] kinds`` take, and what the
        Teacher's ``faultbed.json`` records.
    target : class or str, optional
        The class, or ``"module:Class"`` to import when the kind is first used.
        Without it, a class decorator is returned.

    Returns
    -------
    The class (or, without ``target``, the decorator; a path gives None).

    Raises
    ------
    ValueError
        For a bad name, a class without ``fit``/``score``/``save``/``load`` or whose
        ``kind`` attribute differs, or a kind already registered by another class.

    Notes
    -----
    The class gets ``kind`` as a class attribute unless it defines one (its ``save``
    writes it into the manifest, which :func:`load_teacher
    <faultbed.models.teacher.load_teacher>` reads back). Registering the same class
    (or the class a path names) again is harmless, so a module may be imported twice.
    """
    if not (isinstance(kind, str) and _KIND.match(kind)):
        raise ValueError(
            f"register_teacher: kind must be a lower-case identifier (a-z, 0-9, _), got {kind!r}"
        )
    if target is None:

        def decorator(cls: T) -> T:
            register_teacher(kind, cls)
            return cls

        return decorator
    if isinstance(target, str):
        if not _PATH.match(target):
            raise ValueError(f"register_teacher: {kind!r}: expected 'module:Class', got {target!r}")
    else:
        _check_class(kind, target)
    old = _REGISTRY.get(kind)
    if old is not None and old is not target and _where(old) != _where(target):
        raise ValueError(
            f"register_teacher: Teacher kind {kind!r} is already registered by {_where(old)}"
        )
    if isinstance(target, str):
        if old is None:
            _REGISTRY[kind] = target
        return None
    if target.__dict__.get("kind") is None:
        target.kind = kind
    _REGISTRY[kind] = target
    return target


def teacher_kinds() -> tuple[str, ...]:
    """Every registered Teacher kind, in registration order (the built-in ones first)."""
    _load_plugins()
    return tuple(_REGISTRY)


def teacher_class(kind: str) -> type:
    """The class registered as ``kind``, imported on first use.

    Raises
    ------
    ValueError
        For an unknown kind (listing the known ones) or a path that cannot be imported.
    """
    kinds = teacher_kinds()
    if kind not in _REGISTRY:
        raise ValueError(f"unknown Teacher {kind!r}; choose from {', '.join(kinds)}")
    target = _REGISTRY[kind]
    if isinstance(target, str):
        module, _, name = target.partition(":")
        try:
            obj: Any = importlib.import_module(module)
            for part in name.split("."):
                obj = getattr(obj, part)
        except Exception as exc:  # a user's module failing: one line naming the entry
            raise ValueError(
                f"Teacher kind {kind!r}: cannot import {target} ({type(exc).__name__}: {exc})"
            ) from None
        _check_class(kind, obj)
        # The module may have registered it already (a decorator beside the path).
        register_teacher(kind, obj)
        target = _REGISTRY[kind]
    return target


def _load_plugins() -> None:
    """Load the entry points and ``FAULTBED_TEACHER_MODULES`` once per process."""
    if _PLUGINS["loaded"]:
        return
    _PLUGINS["loaded"] = True  # set first: a plugin may read the registry as it loads
    try:
        for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
            _load(f"entry point {ENTRY_POINT_GROUP}:{ep.name} = {ep.value!r}", ep.value, ep.name)
        for entry in os.environ.get(MODULES_VAR, "").split(","):
            if entry.strip():
                _load(f"{MODULES_VAR}: {entry.strip()}", entry.strip(), None)
    except BaseException:
        _PLUGINS["loaded"] = False  # the error again on the next read, not a partial list
        raise


def _load(where: str, value: str, kind: str | None) -> None:
    if kind is not None and ":" in value:
        try:
            register_teacher(kind, value)
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None
        return
    try:
        importlib.import_module(value)
    except Exception as exc:
        raise ValueError(
            f"{where}: cannot import the module ({type(exc).__name__}: {exc})"
        ) from None


_BUILTIN: dict[str, str] = {
    "tspulse": "faultbed.models.teacher.tspulse:TSPulseTeacher",
    "pca": "faultbed.models.teacher.pca:PCATeacher",
    "ensemble": "faultbed.models.teacher.ensemble:EnsembleTeacher",
    "residual": "faultbed.models.teacher.residual:ResidualTeacher",
}
for _kind, _path in _BUILTIN.items():
    register_teacher(_kind, _path)
