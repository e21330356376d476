"""DC hub-motor model: electrical law, torque, and winding temperature.

Per wheel, with terminal voltage ``V`` from the driver and wheel speed ``omega``:
``i = (V - K omega) / R`` (the armature inductance is neglected: its time constant,
about 1 ms, is shorter than the 5 ms physics step), torque ``tau = K i``. MuJoCo
applies the same law inside every physics substep through a ``general`` actuator with
``gain = K / R`` and ``bias = -K^2 / R * omega``, so the simulated torque and the
reported current agree exactly. The winding resistance rises with temperature (copper,
+0.393 %/K); the winding heats by ``i^2 R`` through a first-order thermal model.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

COPPER_ALPHA = 0.00393  # 1/K, resistance temperature coefficient of copper


@dataclass(frozen=True)
class MotorParams:
    """Nominal parameters of one hub motor, referred to the wheel axle."""

    torque_constant: float = 1.2  # K, N·m/A (= back-EMF constant, V·s/rad)
    resistance: float = 0.35  # winding resistance at 20 °C, ohm
    current_limit: float = 25.0  # driver current limit, A
    thermal_resistance: float = 1.5  # winding to ambient, K/W
    thermal_capacity: float = 250.0  # J/K (time constant R_th * C_th = 375 s)

    def as_dict(self) -> dict[str, float]:
        """Plain dict for the recording's metadata."""
        return asdict(self)


def resistance_at(params: MotorParams, temp_c: float, scale: float = 1.0) -> float:
    """Winding resistance (ohm) at ``temp_c``, times a fault's ``scale``.

    Examples
    --------
    >>> round(resistance_at(MotorParams(), 45.5), 4)
    0.3851
    """
    return params.resistance * (1.0 + COPPER_ALPHA * (temp_c - 20.0)) * scale


def thermal_step(
    params: MotorParams, temp_c: float, power_w: float, ambient_c: float, dt: float
) -> float:
    """Winding temperature after ``dt`` seconds of dissipating ``power_w``.

    Examples
    --------
    >>> p = MotorParams()
    >>> t = 20.0
    >>> for _ in range(100000): t = thermal_step(p, t, 10.0, 20.0, 0.1)
    >>> round(t, 3)  # steady state: ambient + P * R_th
    35.0
    """
    return temp_c + dt * (power_w - (temp_c - ambient_c) / params.thermal_resistance) / (
        params.thermal_capacity
    )
