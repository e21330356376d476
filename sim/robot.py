"""The delivery robot's MuJoCo model (``robot.xml`` beside this file) and its Physics.

:func:`build_model` composes the robot with a terrain heightfield using
``dm_control.mjcf``; :class:`RobotPhysics` is an ``mjcf.Physics`` with one-line named
accessors. The 50 Hz loop in :mod:`faultbed.sim.simulator` uses raw ``mujoco`` calls on
indices cached from these accessors (named indexing is too slow for the hot loop).
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

# Headless: no OpenGL context is needed to simulate (set MUJOCO_GL to render).
os.environ.setdefault("MUJOCO_GL", "disable")

from dm_control import mjcf
from faultbed.sim.effects import WHEELS
from faultbed.sim.terrain import Terrain

XML_PATH = Path(__file__).with_name("robot.xml")
PAYLOAD_BOX_HALF = (0.3, 0.2, 0.05)  # half sizes of the payload volume (m)
MIN_PAYLOAD_KG = 0.05  # the payload body keeps a tiny mass when "empty"


@dataclass(frozen=True)
class RobotGeometry:
    """Geometry and masses of the robot as built from ``robot.xml``."""

    wheel_radius: float = 0.15
    wheelbase: float = 0.5
    track: float = 0.66
    skid_factor: float = 1.6  # effective track / geometric track for skid steering
    chassis_mass: float = 38.0
    wheel_mass: float = 2.5
    encoder_cpr: int = 4096  # encoder counts per wheel revolution

    @property
    def track_eff(self) -> float:
        """Effective track width of skid steering (m)."""
        return self.track * self.skid_factor

    def as_dict(self) -> dict[str, float]:
        """Plain dict for the recording's metadata."""
        d = asdict(self)
        d["track_eff"] = self.track_eff
        return d


def payload_inertia(mass: float) -> np.ndarray:
    """Diagonal inertia (kg m^2) of a payload of ``mass`` filling the payload box.

    Examples
    --------
    >>> payload_inertia(12.0).round(3).tolist()
    [0.17, 0.37, 0.52]
    """
    a, b, c = (2 * h for h in PAYLOAD_BOX_HALF)
    return mass / 12.0 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])


def build_model(terrain: Terrain | None = None) -> mjcf.RootElement:
    """The robot, its four wheel contact planes and (for display) the terrain.

    Each wheel collides only with its own plane (collision bit 1..4), a mocap body
    that the simulator keeps tangent to the terrain under that wheel at every sample:
    four sphere-plane contacts are exact for smooth terrain and far cheaper than
    sphere-heightfield collisions. The heightfield (or a flat plane) has no collision.
    """
    root = mjcf.from_path(str(XML_PATH))
    for i, w in enumerate(WHEELS):
        body = root.worldbody.add("body", name=f"ground_{w}", mocap=True)
        body.add(
            "geom",
            name=f"ground_{w}_plane",
            type="plane",
            size=[0.4, 0.4, 0.05],
            contype=0,
            conaffinity=1 << (i + 1),
            rgba=[0.3, 0.3, 0.3, 0.2],
            group=2,
        )
    if terrain is None:
        root.worldbody.add(
            "geom", name="ground", type="plane", size=[100, 100, 0.1], contype=0, conaffinity=0
        )
        return root
    n = terrain.heights.shape[0]
    _, span, base = terrain.hfield()
    hfield = root.asset.add(
        "hfield", name="terrain", nrow=n, ncol=n, size=[terrain.half, terrain.half, span, 0.5]
    )
    root.worldbody.add(
        # World geoms' poses are fixed at compile time: the base height goes in here.
        "geom",
        name="ground",
        type="hfield",
        hfield=hfield,
        pos=[0.0, 0.0, base],
        contype=0,
        conaffinity=0,
        rgba=[0.45, 0.55, 0.4, 1],
    )
    return root


class RobotPhysics(mjcf.Physics):
    """``mjcf.Physics`` of the robot with named accessors (dm_control style)."""

    def chassis_position(self) -> np.ndarray:
        """World position of the chassis frame (m)."""
        return self.named.data.xpos["chassis"].copy()

    def chassis_quaternion(self) -> np.ndarray:
        """Orientation of the chassis (w, x, y, z)."""
        return self.named.data.xquat["chassis"].copy()

    def wheel_speeds(self) -> np.ndarray:
        """Wheel angular speeds (rad/s), order fl, fr, rl, rr."""
        return np.array([self.named.data.qvel[f"wheel_{w}_joint"][0] for w in WHEELS])

    def wheel_angles(self) -> np.ndarray:
        """Wheel angles (rad), order fl, fr, rl, rr."""
        return np.array([self.named.data.qpos[f"wheel_{w}_joint"][0] for w in WHEELS])

    def payload_mass(self) -> float:
        """Current mass of the payload body (kg)."""
        return float(self.named.model.body_mass["payload"])

    def total_mass(self) -> float:
        """Mass of the whole robot including the payload as it is now (kg).

        Summed from ``body_mass`` (``body_subtreemass`` is fixed at compile time and
        misses run-time payload changes).
        """
        root = self.body_id("chassis")
        mask = self.model.body_rootid == root
        return float(self.model.body_mass[mask].sum())

    def imu_accel(self) -> np.ndarray:
        """MuJoCo accelerometer at the IMU site, body frame (m/s^2)."""
        return self.named.data.sensordata["imu_accel"].copy()

    def imu_gyro(self) -> np.ndarray:
        """MuJoCo gyro at the IMU site, body frame (rad/s)."""
        return self.named.data.sensordata["imu_gyro"].copy()

    def gnss_antenna(self) -> np.ndarray:
        """World position of the GNSS antenna (m)."""
        return self.named.data.sensordata["gnss_pos"].copy()

    def motor_voltages(self) -> np.ndarray:
        """Motor terminal voltages currently applied (the actuator controls)."""
        return np.array([self.named.data.ctrl[f"motor_{w}"] for w in WHEELS])

    def wheel_body_ids(self) -> list[int]:
        """Body ids of the four wheels."""
        return [self.model.name2id(f"wheel_{w}", "body") for w in WHEELS]

    def wheel_geom_ids(self) -> list[int]:
        """Geom ids of the four wheels' collision spheres."""
        return [self.model.name2id(f"wheel_{w}_geom", "geom") for w in WHEELS]

    def wheel_dof_ids(self) -> list[int]:
        """Degree-of-freedom (qvel) indices of the four wheel joints."""
        return [
            int(self.model.jnt_dofadr[self.model.name2id(f"wheel_{w}_joint", "joint")])
            for w in WHEELS
        ]

    def wheel_qpos_ids(self) -> list[int]:
        """qpos indices of the four wheel joints."""
        return [
            int(self.model.jnt_qposadr[self.model.name2id(f"wheel_{w}_joint", "joint")])
            for w in WHEELS
        ]

    def motor_ids(self) -> list[int]:
        """Actuator ids of the four motors."""
        return [self.model.name2id(f"motor_{w}", "actuator") for w in WHEELS]

    def sensor_slice(self, name: str) -> slice:
        """The ``sensordata`` slice of a named sensor."""
        i = self.model.name2id(name, "sensor")
        adr = int(self.model.sensor_adr[i])
        return slice(adr, adr + int(self.model.sensor_dim[i]))

    def ground_mocap_ids(self) -> list[int]:
        """Mocap indices of the four wheel contact planes."""
        return [int(self.model.body_mocapid[self.body_id(f"ground_{w}")]) for w in WHEELS]

    def body_id(self, name: str) -> int:
        """Id of a named body."""
        return self.model.name2id(name, "body")


def make_physics(terrain: Terrain | None = None) -> RobotPhysics:
    """Compile the robot on ``terrain`` and load the terrain heights."""
    physics = RobotPhysics.from_mjcf_model(build_model(terrain))
    if terrain is not None:
        data, _, _ = terrain.hfield()
        physics.model.hfield_data[:] = data
    return physics
