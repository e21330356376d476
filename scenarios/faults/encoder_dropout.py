"""``encoder_dropout``: one wheel encoder stops reporting (reads zero)."""

from __future__ import annotations

from dataclasses import dataclass

from faultbed.scenarios.faults.base import Fault, register_fault
from faultbed.scenarios.faults.draws import KindDraw
from faultbed.sim.effects import WHEELS, Effects


@register_fault
@dataclass(frozen=True, kw_only=True)
class EncoderDropout(Fault):
    """One wheel's encoder reads 0 (a loose connector); the wheel keeps turning.

    Signature: ``wheel.<target>.speed`` is exactly 0 while the motor current and the
    GNSS speed show motion; ``odom.v`` drops by about a quarter of the speed and
    ``odom.w`` shows a false turn. Usually ``intermittent``. Any level > 0 drops it.

    Examples
    --------
    >>> from faultbed.sim.effects import Effects
    >>> e = Effects()
    >>> EncoderDropout(start=0, duration=1, target="fl").apply(e, 1.0)
    >>> e.encoder_dropout.tolist()
    [True, False, False, False]
    """

    kind = "encoder_dropout"
    target_kind = "wheel"
    draws = KindDraw({}, WHEELS)

    def apply(self, effects: Effects, level: float) -> None:
        effects.encoder_dropout[self.wheel()] = True
