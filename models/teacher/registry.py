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

from typing import Any

from faultbed.plugins import Registry

__all__ = [
    "ENTRY_POINT_GROUP",
    "MODULES_VAR",
    "TEACHERS",
    "register_teacher",
    "teacher_class",
    "teacher_kinds",
]

ENTRY_POINT_GROUP = "faultbed.teachers"
MODULES_VAR = "FAULTBED_TEACHER_MODULES"

#: The registry (:class:`faultbed.plugins.Registry`); every Teacher class has the
#: methods of the Teacher protocol (models/teacher/__init__).
TEACHERS = Registry(
    "Teacher",
    "register_teacher",
    group=ENTRY_POINT_GROUP,
    env=MODULES_VAR,
    attr="kind",
    methods=("fit", "score", "save", "load"),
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
    return TEACHERS.register(kind, target)


def teacher_kinds() -> tuple[str, ...]:
    """Every registered Teacher kind, in registration order (the built-in ones first)."""
    return TEACHERS.names()


def teacher_class(kind: str) -> type:
    """The class registered as ``kind``, imported on first use.

    Raises
    ------
    ValueError
        For an unknown kind (listing the known ones) or a path that cannot be imported.
    """
    return TEACHERS.get(kind)


_BUILTIN: dict[str, str] = {
    "tspulse": "faultbed.models.teacher.tspulse:TSPulseTeacher",
    "pca": "faultbed.models.teacher.pca:PCATeacher",
    "ensemble": "faultbed.models.teacher.ensemble:EnsembleTeacher",
    "residual": "faultbed.models.teacher.residual:ResidualTeacher",
}
for _kind, _path in _BUILTIN.items():
    register_teacher(_kind, _path)
