"""The fault protocol: a base class, its parameter declarations and the registry.

A fault kind is one small frozen dataclass that subclasses :class:`Fault`, declares
its physical parameters with :func:`param`, writes into the simulator's
:class:`~sim.effects.Effects` in :meth:`Fault.apply`, and is registered by name with
:func:`register_fault`. Nothing else needs editing to add one: the scenario format,
the validator and the command line read the registry.

Every fault acts on its window ``[start, start + duration)`` with an onset
:mod:`profile <scenarios.faults.profiles>`; :meth:`Fault.intensity` is exactly 0
outside the window and wherever the fault has no effect, which the simulator turns
into the recording's label.
"""

from __future__ import annotations

import dataclasses
import fnmatch
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from faultbed.scenarios.faults.draws import KindDraw
from faultbed.scenarios.faults.profiles import TIME_EPS, Abrupt, Profile
from faultbed.sim.channels import CHANNEL_NAMES
from faultbed.sim.effects import WHEELS, Effects

from faultbed.checks import is_finite_number

_REQUIRED = dataclasses.MISSING


@dataclass(frozen=True)
class Param:
    """Declaration of one fault parameter: type, unit, meaning and bounds.

    ``type`` is ``"float"`` (a number), ``"vector3"`` (three numbers), ``"bool"`` or
    ``"choice"`` (one of the strings ``choices``). Bounds apply to a float;
    ``low_open`` / ``high_open`` make them strict.
    """

    type: str
    unit: str
    doc: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple[str, ...] = ()

    def expected(self) -> str:
        """What a valid value looks like, in words (for error messages)."""
        if self.type == "vector3":
            return f"a list of 3 numbers ({self.unit})"
        if self.type == "bool":
            return "true or false"
        if self.type == "choice":
            return f"one of {', '.join(self.choices)}"
        lo = "" if self.low is None else f"{'>' if self.low_open else '>='} {self.low:g}"
        hi = "" if self.high is None else f"{'<' if self.high_open else '<='} {self.high:g}"
        bounds = " and ".join(b for b in (lo, hi) if b)
        return f"a number{' ' + bounds if bounds else ''} ({self.unit})"

    def coerce(self, key: str, value: Any) -> Any:
        """Check ``value`` and return it as stored (float, tuple of 3 floats, bool).

        Raises
        ------
        ValueError
            Naming ``key`` and what was expected.
        """
        bad = ValueError(f"{key}: expected {self.expected()}, got {value!r}")
        if self.type == "choice":
            if not isinstance(value, str) or value not in self.choices:
                raise bad
            return value
        if self.type == "bool":
            if not isinstance(value, bool | np.bool_):
                raise bad
            return bool(value)
        if self.type == "vector3":
            if not isinstance(value, list | tuple | np.ndarray) or len(value) != 3:
                raise bad
            if not all(is_finite_number(v) for v in value):
                raise bad
            return tuple(float(v) for v in value)
        if not is_finite_number(value):
            raise bad
        v = float(value)
        if self.low is not None and (v < self.low or (self.low_open and v == self.low)):
            raise bad
        if self.high is not None and (v > self.high or (self.high_open and v == self.high)):
            raise bad
        return v


def param(
    type: str = "float",
    *,
    unit: str,
    doc: str,
    default: Any = _REQUIRED,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
    choices: tuple[str, ...] = (),
) -> Any:
    """Declare a fault parameter as a dataclass field (no ``default``: required).

    Examples
    --------
    >>> from dataclasses import fields
    >>> @dataclass(frozen=True, kw_only=True)
    ... class Demo(Fault):
    ...     gain: float = param(unit="1", doc="a gain", default=1.0, low=0)
    >>> Demo.declared()["gain"].expected()
    'a number >= 0 (1)'
    """
    spec = Param(type, unit, doc, low, high, low_open, high_open, tuple(choices))
    return field(default=default, metadata={"param": spec})


@dataclass(frozen=True, kw_only=True)
class Fault:
    """Base of every fault kind.

    Parameters
    ----------
    start : float
        Window start, seconds from mission start.
    duration : float
        Window length (s), > 0.
    profile : Profile
        Onset profile (:class:`~scenarios.faults.profiles.Abrupt` by default).
    target : str or None
        What the fault acts on, for kinds that take one: a wheel (``fl``, ``fr``,
        ``rl``, ``rr``) or a channel name / glob pattern.
    name : str
        The fault's name in the ``fault`` column and metadata; defaults to the kind.

    Subclasses set the class attributes ``kind`` (registry name), ``target_kind``
    (``None``, ``"wheel"`` or ``"channel"``) and implement :meth:`apply`. Setting
    ``draws`` (a :class:`~scenarios.faults.draws.KindDraw`) lets simulation-driven
    augmentation draw the kind; left ``None``, it is never drawn.
    """

    kind: ClassVar[str] = ""
    target_kind: ClassVar[str | None] = None
    draws: ClassVar[KindDraw | None] = None

    start: float
    duration: float
    profile: Profile = field(default_factory=Abrupt)
    target: str | None = None
    name: str = ""

    def __post_init__(self) -> None:
        if not self.name:
            object.__setattr__(self, "name", self.kind)
        for key in ("start", "duration"):
            value = getattr(self, key)
            if not is_finite_number(value):
                raise ValueError(f"{key}: expected a number of seconds, got {value!r}")
            object.__setattr__(self, key, float(value))
        if self.start < 0:
            raise ValueError(f"start: expected >= 0 seconds, got {self.start:g}")
        if self.duration <= 0:
            raise ValueError(f"duration: expected > 0 seconds, got {self.duration:g}")
        if "+" in self.name:
            raise ValueError(f"name: '+' separates fault names in recordings, got {self.name!r}")
        self.profile.check(self.duration)
        self._check_target()
        for key, spec in self.declared().items():
            object.__setattr__(self, key, spec.coerce(key, getattr(self, key)))
        self.check()

    # -- declarations -----------------------------------------------------------------
    @classmethod
    def declared(cls) -> dict[str, Param]:
        """The kind's own parameters, name -> :class:`Param`, in declaration order."""
        return {
            f.name: f.metadata["param"] for f in dataclasses.fields(cls) if "param" in f.metadata
        }

    @classmethod
    def required(cls) -> tuple[str, ...]:
        """Names of the parameters that have no default."""
        return tuple(
            f.name
            for f in dataclasses.fields(cls)
            if "param" in f.metadata and f.default is _REQUIRED and f.default_factory is _REQUIRED
        )

    @classmethod
    def summary(cls) -> str:
        """First line of the kind's docstring."""
        return (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else ""

    def check(self) -> None:
        """Kind-specific checks across parameters; raise ``ValueError`` naming one."""

    def _check_target(self) -> None:
        if self.target_kind is None:
            if self.target is not None:
                raise ValueError(f"target: fault kind {self.kind!r} takes no target")
            return
        if self.target is None:
            raise ValueError(f"target: fault kind {self.kind!r} needs a {self.target_kind} target")
        if not isinstance(self.target, str):
            raise ValueError(f"target: expected a string, got {self.target!r}")
        if self.target_kind == "wheel" and self.target not in WHEELS:
            raise ValueError(
                f"target: unknown wheel {self.target!r}; expected one of {', '.join(WHEELS)}"
            )
        if self.target_kind == "channel" and not self.channels():
            raise ValueError(
                f"target: {self.target!r} matches no channel (see `faultbed inspect` "
                "or sim.channels.CHANNELS for the names; globs like 'imu.gyro.*' work)"
            )

    # -- what the simulator calls -----------------------------------------------------
    @property
    def end(self) -> float:
        """Window end (s), exclusive."""
        return self.start + self.duration

    def intensity(self, t: float) -> float:
        """Level of the fault at time ``t`` (s), in [0, 1]; exactly 0 without effect.

        Examples
        --------
        >>> from faultbed.scenarios.faults import make_fault
        >>> f = make_fault("power_drain", start=1.0, duration=2.0,
        ...                parameters={"resistance_ohm": 10.0})
        >>> [f.intensity(t) for t in (0.98, 1.0, 2.98, 3.0)]
        [0.0, 1.0, 1.0, 0.0]
        """
        u = t - self.start
        if u < -TIME_EPS or u >= self.duration - TIME_EPS:
            return 0.0
        return self.profile.level(max(u, 0.0))

    def apply(self, effects: Effects, level: float) -> None:  # pragma: no cover
        """Write the fault's effect at ``level`` (0 < level <= 1) into ``effects``.

        Faults compose: scales multiply and offsets add, so overlapping faults on the
        same hook combine instead of overwriting each other.
        """
        raise NotImplementedError

    # -- helpers for subclasses -------------------------------------------------------
    def wheel(self) -> int:
        """Index of the target wheel in the ``Effects`` per-wheel arrays."""
        return WHEELS.index(self.target)

    def channels(self) -> tuple[str, ...]:
        """Channel names matched by the target (a name or a glob pattern)."""
        if self.target is None:
            return ()
        return tuple(c for c in CHANNEL_NAMES if fnmatch.fnmatchcase(c, self.target))

    # -- description ------------------------------------------------------------------
    def parameters(self) -> dict[str, Any]:
        """The kind's own parameter values (vectors as lists), JSON-ready."""
        out: dict[str, Any] = {}
        for key in self.declared():
            value = getattr(self, key)
            out[key] = list(value) if isinstance(value, tuple) else value
        return out

    def window(self) -> dict[str, Any]:
        """The metadata entry: name, kind, start, end, profile, parameters, target.

        Profile parameters (``ramp_s``, ``period_s``, ``duty``) sit beside the kind's
        own parameters.

        Examples
        --------
        >>> from faultbed.scenarios.faults import make_fault
        >>> make_fault("gnss_jamming", start=5, duration=10,
        ...            parameters={"suppression_db": 20}).window()["end"]
        15.0
        """
        return {
            "name": self.name,
            "kind": self.kind,
            "start": self.start,
            "end": self.end,
            "profile": self.profile.name,
            "target": self.target,
            "parameters": {**self.profile.parameters(), **self.parameters()},
        }

    def replace(self, **changes: Any) -> Fault:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


def scaled(nominal: float, scale: float, level: float) -> float:
    """Interpolate a factor from 1 (level 0) to ``scale`` (level 1).

    >>> scaled(1.0, 0.5, 0.5)
    0.75
    """
    # (1 - level) + level * scale is exact at both ends (1 and scale).
    return nominal * ((1.0 - level) + level * scale)


# -- registry ---------------------------------------------------------------------------
_REGISTRY: dict[str, type[Fault]] = {}


def register_fault(cls: type[Fault]) -> type[Fault]:
    """Class decorator: register a fault kind under ``cls.kind``.

    Raises
    ------
    ValueError
        When the kind is empty or already taken by another class.
    """
    if not (isinstance(cls, type) and issubclass(cls, Fault)):
        raise ValueError(f"register_fault: {cls!r} is not a Fault subclass")
    kind = cls.kind
    if not kind or not kind.isidentifier():
        raise ValueError(f"register_fault: {cls.__name__}.kind must be an identifier, got {kind!r}")
    old = _REGISTRY.get(kind)
    same = old is not None and (old.__module__, old.__qualname__) == (
        cls.__module__,
        cls.__qualname__,
    )
    if old is not None and not same:
        raise ValueError(
            f"register_fault: kind {kind!r} is already registered by "
            f"{old.__module__}.{old.__qualname__}"
        )
    _REGISTRY[kind] = cls
    return cls


def fault_kinds() -> dict[str, type[Fault]]:
    """Every registered kind, name -> class, sorted by name."""
    return dict(sorted(_REGISTRY.items()))


def fault_class(kind: str) -> type[Fault]:
    """The class registered as ``kind``.

    Raises
    ------
    ValueError
        For an unknown kind, listing the known ones.
    """
    try:
        return _REGISTRY[kind]
    except (KeyError, TypeError):
        raise ValueError(
            f"kind: unknown fault kind {kind!r}; known kinds: {', '.join(sorted(_REGISTRY))}"
        ) from None


def make_fault(
    kind: str,
    *,
    start: float,
    duration: float,
    profile: Profile | None = None,
    target: str | None = None,
    name: str | None = None,
    parameters: Mapping[str, Any] | None = None,
) -> Fault:
    """Build a fault of a registered kind from its parameters (validated).

    Raises
    ------
    ValueError
        Unknown kind, unknown or missing parameter, a value of the wrong type or out
        of range; the message starts with the offending field.

    Examples
    --------
    >>> f = make_fault("overload", start=10, duration=20, parameters={"mass_kg": 30})
    >>> f.name, f.mass_kg, f.end
    ('overload', 30.0, 30.0)
    """
    cls = fault_class(kind)
    parameters = dict(parameters or {})
    declared = cls.declared()
    for key in parameters:
        if key not in declared:
            known = ", ".join(declared) or "none"
            raise ValueError(
                f"parameters.{key}: unknown parameter of {kind!r}; expected one of: {known}"
            )
    for key in cls.required():
        if key not in parameters:
            spec = declared[key]
            raise ValueError(
                f"parameters.{key}: missing, {kind!r} needs it ({spec.doc}; {spec.expected()})"
            )
    try:
        return cls(
            start=start,
            duration=duration,
            profile=profile or Abrupt(),
            target=target,
            name=name or "",
            **parameters,
        )
    except ValueError as exc:
        msg = str(exc)
        if msg.split(":")[0] in declared:
            msg = "parameters." + msg
        raise ValueError(msg) from None
