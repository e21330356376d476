"""``bearing_drag``: a failing wheel bearing adds viscous drag on one axle."""

from __future__ import annotations

from dataclasses import dataclass

from faultbed.scenarios.faults.base import Fault, param, register_fault
from faultbed.scenarios.faults.draws import KindDraw, Uniform
from faultbed.sim.effects import WHEELS, Effects


@register_fault
@dataclass(frozen=True, kw_only=True)
class BearingDrag(Fault):
    """Extra viscous drag (N·m·s/rad) on one wheel's axle (a dry or damaged bearing).

    Signature: the target motor supplies an extra ``drag * speed`` of torque, so its
    current rises by about ``drag * speed / kt`` while cruising, and so does the
    battery current; its winding warms up.

    Examples
    --------
    >>> from faultbed.sim.effects import Effects
    >>> e = Effects()
    >>> BearingDrag(start=0, duration=1, target="rr", drag_nms=0.5).apply(e, 1.0)
    >>> e.bearing_drag.tolist()
    [0.0, 0.0, 0.0, 0.5]
    """

    kind = "bearing_drag"
    target_kind = "wheel"
    draws = KindDraw({"drag_nms": Uniform(0.2, 0.8)}, WHEELS)

    drag_nms: float = param(
        unit="N·m·s/rad", doc="extra viscous drag on the axle", low=0, low_open=True
    )

    def apply(self, effects: Effects, level: float) -> None:
        effects.bearing_drag[self.wheel()] += level * self.drag_nms
