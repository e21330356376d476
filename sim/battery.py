"""Battery pack: equivalent circuit with one RC pair, coulomb counting, temperature.

Terminal voltage ``V = OCV(SoC) - V_rc - R0 I``. The load is a power draw ``P`` (motor
drivers and a constant electronics load) plus a parasitic conductance ``G`` across the
terminals, so ``I = P / V + G V``; solved exactly for ``V`` each 50 Hz sample. The RC
pair (``R1``, ``C1``) gives the slow sag and recovery after load steps.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

# Open-circuit voltage of a 7S Li-ion pack against state of charge (typical NMC curve).
_SOC_POINTS = (0.0, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
_CELL_OCV = (3.00, 3.30, 3.45, 3.57, 3.63, 3.68, 3.73, 3.80, 3.88, 3.96, 4.06, 4.18)


@dataclass(frozen=True)
class BatteryParams:
    """Nominal parameters of the 7S 20 Ah Li-ion pack (about 26 V, 520 Wh)."""

    cells_in_series: int = 7
    capacity_ah: float = 20.0
    r0: float = 0.06  # ohmic resistance, ohm
    r1: float = 0.03  # RC-pair resistance, ohm
    c1: float = 2000.0  # RC-pair capacitance, F (time constant 60 s)
    electronics_w: float = 45.0  # computers, sensors, radios: constant load
    driver_efficiency: float = 0.94  # motor drivers, both ways
    thermal_resistance: float = 0.8  # pack to ambient, K/W
    thermal_capacity: float = 4000.0  # J/K
    soc_points: tuple[float, ...] = field(default=_SOC_POINTS)
    cell_ocv: tuple[float, ...] = field(default=_CELL_OCV)

    def as_dict(self) -> dict:
        """Plain dict for the recording's metadata."""
        d = asdict(self)
        d["soc_points"], d["cell_ocv"] = list(self.soc_points), list(self.cell_ocv)
        return d


def open_circuit_voltage(params: BatteryParams, soc: float) -> float:
    """Pack open-circuit voltage (V) at state of charge ``soc`` (clipped to 0..1).

    Examples
    --------
    >>> round(open_circuit_voltage(BatteryParams(), 1.0), 2)
    29.26
    >>> open_circuit_voltage(BatteryParams(), 0.5) < open_circuit_voltage(BatteryParams(), 0.6)
    True
    """
    s = min(max(soc, 0.0), 1.0)
    return params.cells_in_series * float(np.interp(s, params.soc_points, params.cell_ocv))


class Battery:
    """State of the pack, advanced one sample at a time with plain floats."""

    def __init__(self, params: BatteryParams, soc: float, temp_c: float):
        self.p = params
        self.soc = float(soc)
        self.v_rc = 0.0
        self.temp = float(temp_c)
        self.voltage = open_circuit_voltage(params, soc)
        self.current = 0.0
        # OCV table as a fine Python list for a cheap lookup in the loop.
        grid = np.linspace(0.0, 1.0, 1001)
        self._ocv = [open_circuit_voltage(params, s) for s in grid]

    def ocv(self) -> float:
        """Open-circuit voltage now (V)."""
        s = self.soc
        f = (0.0 if s < 0.0 else (1.0 if s > 1.0 else s)) * 1000.0
        i = int(f)
        if i >= 1000:
            return self._ocv[1000]
        a = f - i
        return self._ocv[i] * (1 - a) + self._ocv[i + 1] * a

    def step(
        self, power_w: float, conductance: float, r_scale: float, ambient_c: float, dt: float
    ) -> None:
        """Advance ``dt`` seconds with a power draw and a parasitic conductance.

        The terminal voltage solves ``V = E - R0 (P / V + G V)`` with
        ``E = OCV - V_rc``; past the pack's maximum power it sits at that point.
        """
        p = self.p
        r0 = p.r0 * r_scale
        r1 = p.r1 * r_scale
        e = self.ocv() - self.v_rc
        a = 1.0 + r0 * conductance
        disc = e * e - 4.0 * a * r0 * power_w
        v = (e + math.sqrt(disc)) / (2.0 * a) if disc > 0.0 else e / (2.0 * a)
        i = (e - v) / r0 if r0 > 0 else power_w / max(v, 1e-6) + conductance * v
        # RC pair: exact exponential update for a current held over dt.
        tau = r1 * p.c1
        decay = math.exp(-dt / tau)
        self.v_rc = self.v_rc * decay + r1 * i * (1.0 - decay)
        # Coulomb counting, kept in [0, 1]: the BMS stops discharge when empty and
        # regenerative charge when full.
        self.soc = min(1.0, max(0.0, self.soc - i * dt / (3600.0 * p.capacity_ah)))
        heat = i * i * r0 + self.v_rc * self.v_rc / r1
        self.temp += (
            dt * (heat - (self.temp - ambient_c) / p.thermal_resistance) / (p.thermal_capacity)
        )
        self.voltage = v
        self.current = i
