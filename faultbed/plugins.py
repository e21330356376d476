"""Registries of named classes that plugins extend: one implementation for every kind.

Teachers (:mod:`faultbed.models.teacher.registry`) and feedback strategies
(:mod:`faultbed.detector.online.strategies`) are each a :class:`Registry`: a name maps
to a class, or to the path ``"module:Class"`` imported only when the name is first
used (so listing the built-in Teachers never imports torch). Names from outside the
project are found in two places, loaded the first time the registry is read:

- installed packages: every entry point of the registry's group (for example
  ``faultbed.teachers``); its name is the registered name and its value the class
  (``"my_pkg.mod:MyClass"``, imported on first use) or a module that registers its
  classes when imported;
- an environment variable (for example ``FAULTBED_TEACHER_MODULES``):
  comma-separated module names, each imported.

Anything that can go wrong (a bad name, a clash, a module that does not import) is a
one-line ``ValueError`` naming the entry. Fault kinds keep their own registry
(:mod:`faultbed.scenarios.faults`): a fault kind is a dataclass registered by its
``kind`` field, and its modules are all imported eagerly.

This module imports nothing of faultbed's, so every layer may use it.

Examples
--------
>>> r = Registry("Widget", "register_widget", group="x.widgets", env="X_WIDGETS",
...              attr="kind", methods=("run",))
>>> @r.register("spin")
... class Spin:
...     def run(self): return "spinning"
>>> r.names(), r.get("spin").kind
(('spin',), 'spin')
>>> r.get("nope")
Traceback (most recent call last):
...
ValueError: unknown Widget 'nope'; choose from spin
"""

from __future__ import annotations

import importlib
import importlib.metadata
import os
import re
from collections.abc import Callable, Sequence
from typing import Any

__all__ = ["Registry", "import_path"]

# Names appear in manifests, TOML tables and on the command line.
_NAME = re.compile(r"[a-z][a-z0-9_]*\Z")
_PATH = re.compile(r"[A-Za-z_][\w.]*:[A-Za-z_][\w.]*\Z")


def import_path(path: str) -> Any:
    """The object ``"module:Name"`` (``Name`` may be dotted) names, imported.

    Raises
    ------
    ValueError
        When the path is malformed or its import fails (one line, with the cause).
    """
    if not (isinstance(path, str) and _PATH.match(path)):
        raise ValueError(f"expected 'module:Class', got {path!r}")
    module, _, name = path.partition(":")
    try:
        obj: Any = importlib.import_module(module)
        for part in name.split("."):
            obj = getattr(obj, part)
    except Exception as exc:  # a user's module failing: one line naming the entry
        raise ValueError(f"cannot import {path} ({type(exc).__name__}: {exc})") from None
    return obj


class Registry:
    """Names -> classes, with lazy ``"module:Class"`` paths, entry points and an
    environment variable (see the module notes).

    Parameters
    ----------
    noun : str
        What is registered, in messages (``"Teacher"``).
    fn : str
        The public registering function's name, in messages (``"register_teacher"``).
    group : str
        The entry-point group.
    env : str
        The environment variable listing modules to import.
    attr : str
        The class attribute that holds the registered name; a class that does not
        define its own gets it.
    methods : sequence of str
        Methods every registered class must have.
    check : callable, optional
        ``check(name, cls)`` raising ``ValueError`` for a class that does not fit.
    """

    def __init__(
        self,
        noun: str,
        fn: str,
        *,
        group: str,
        env: str,
        attr: str,
        methods: Sequence[str] = (),
        check: Callable[[str, type], None] | None = None,
    ) -> None:
        self.noun, self.fn, self.group, self.env, self.attr = noun, fn, group, env, attr
        self.methods = tuple(methods)
        self._check_extra = check
        # name -> class, or "module:Class" until first used; in registration order.
        self.entries: dict[str, Any] = {}
        self.plugins_loaded = False

    def assert_class(self, cls: Any) -> str:
        """:meth:`check_class` for a contract check: ``AssertionError`` (one line)
        instead of ``ValueError``; returns the class's ``"module:Class"``."""
        own = getattr(cls, self.attr, None)
        try:
            self.check_class(own if isinstance(own, str) and own else "checked", cls)
        except ValueError as exc:
            raise AssertionError(str(exc)) from None
        return f"{cls.__module__}:{cls.__qualname__}"

    # -- registering --------------------------------------------------------------------
    @staticmethod
    def where(target: Any) -> str:
        """``"module:Class"`` of a class or path."""
        return target if isinstance(target, str) else f"{target.__module__}:{target.__qualname__}"

    def check_class(self, name: str, cls: Any) -> None:
        """Refuse what cannot be registered as ``name`` (one line)."""
        if not isinstance(cls, type):
            raise ValueError(f"{self.fn}: {name!r}: expected a class, got {cls!r}")
        missing = [m for m in self.methods if not callable(getattr(cls, m, None))]
        if missing:
            has = ", ".join(self.methods[:-1]) + " and " + self.methods[-1]
            raise ValueError(
                f"{self.fn}: {cls.__name__} lacks {', '.join(missing)} (a {self.noun} has {has})"
            )
        own = cls.__dict__.get(self.attr)  # its own: one inherited from a base is replaced
        if own is not None and own != name:
            raise ValueError(
                f"{self.fn}: {cls.__name__}.{self.attr} is {own!r}, registered as {name!r}"
            )
        if self._check_extra is not None:
            self._check_extra(name, cls)

    def register(self, name: str, target: type | str | None = None) -> Any:
        """Register ``target`` (a class, or ``"module:Class"``) under ``name``.

        Without ``target``, a class decorator is returned. Registering the same class
        (or the class a path names) again is harmless, so a module may be imported
        twice. Returns the class (a path gives None).
        """
        if not (isinstance(name, str) and _NAME.match(name)):
            raise ValueError(
                f"{self.fn}: {self.attr} must be a lower-case identifier (a-z, 0-9, _), "
                f"got {name!r}"
            )
        if target is None:

            def decorator(cls: type) -> type:
                self.register(name, cls)
                return cls

            return decorator
        if isinstance(target, str):
            if not _PATH.match(target):
                raise ValueError(f"{self.fn}: {name!r}: expected 'module:Class', got {target!r}")
        else:
            self.check_class(name, target)
        old = self.entries.get(name)
        if old is not None and old is not target and self.where(old) != self.where(target):
            raise ValueError(
                f"{self.fn}: {self.noun} kind {name!r} is already registered by {self.where(old)}"
            )
        if isinstance(target, str):
            if old is None:
                self.entries[name] = target
            return None
        if target.__dict__.get(self.attr) is None:
            setattr(target, self.attr, name)
        self.entries[name] = target
        return target

    # -- reading ------------------------------------------------------------------------
    def names(self) -> tuple[str, ...]:
        """Every registered name, in registration order (the built-in ones first)."""
        self._load_plugins()
        return tuple(self.entries)

    def get(self, name: str) -> type:
        """The class registered as ``name``, imported on first use.

        Raises
        ------
        ValueError
            For an unknown name (listing the known ones) or a path that cannot be
            imported.
        """
        names = self.names()
        if name not in self.entries:
            raise ValueError(f"unknown {self.noun} {name!r}; choose from {', '.join(names)}")
        target = self.entries[name]
        if isinstance(target, str):
            try:
                obj = import_path(target)
            except ValueError as exc:
                raise ValueError(f"{self.noun} kind {name!r}: {exc}") from None
            self.check_class(name, obj)
            # The module may have registered it already (a decorator beside the path).
            self.register(name, obj)
            target = self.entries[name]
        return target

    def resolve(self, name_or_path: str) -> type:
        """A registered name, or a ``"module:Class"`` path not registered (checked and
        returned, not registered).

        Raises
        ------
        ValueError
            For an unknown name (listing the known ones, and saying that a path is
            taken too), or a path that does not import or names no fitting class.
        """
        if isinstance(name_or_path, str) and ":" not in name_or_path:
            names = self.names()
            if name_or_path not in self.entries:
                raise ValueError(
                    f"unknown {self.noun} {name_or_path!r} (expected one of "
                    f"{', '.join(names)}, or module:Class)"
                )
        if isinstance(name_or_path, str) and ":" in name_or_path:
            for k, v in self.entries.items():
                if isinstance(v, str) and v == name_or_path:
                    return self.get(k)
            cls = import_path(name_or_path)
            own = getattr(cls, self.attr, None)
            self.check_class(own if isinstance(own, str) and own else "path", cls)
            return cls
        return self.get(name_or_path)

    def _load_plugins(self) -> None:
        """Load the entry points and the environment variable's modules once."""
        if self.plugins_loaded:
            return
        self.plugins_loaded = True  # set first: a plugin may read the registry as it loads
        try:
            for ep in importlib.metadata.entry_points(group=self.group):
                self._load(f"entry point {self.group}:{ep.name} = {ep.value!r}", ep.value, ep.name)
            for entry in os.environ.get(self.env, "").split(","):
                if entry.strip():
                    self._load(f"{self.env}: {entry.strip()}", entry.strip(), None)
        except BaseException:
            self.plugins_loaded = False  # the error again on the next read, not a partial list
            raise

    def _load(self, where: str, value: str, name: str | None) -> None:
        if name is not None and ":" in value:
            try:
                self.register(name, value)
            except ValueError as exc:
                raise ValueError(f"{where}: {exc}") from None
            return
        try:
            importlib.import_module(value)
        except Exception as exc:
            raise ValueError(
                f"{where}: cannot import the module ({type(exc).__name__}: {exc})"
            ) from None
