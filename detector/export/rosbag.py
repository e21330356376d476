"""A recording as a ROS 2 bag: MCAP storage, CDR serialization, standard messages.

Written with the pure-Python ``rosbags`` library (the optional extra
``faultbed[ros]``), so no ROS installation is needed to write it, and Foxglove,
PlotJuggler and ``ros2 bag play`` read it without plugins. ``docs/export.md`` lists
every topic, field, unit and convention; :data:`TOPICS` is the same list in code.

Conventions:

- time: every message of sample k carries the stamp ``epoch + t_k`` (header stamp and
  bag log time alike), ``epoch`` a documented instant (default 2024-01-01T00:00:00Z);
- frames: ``base_link`` is the robot body (x forward, y left, z up, REP 103),
  ``odom`` the wheel-odometry frame (pose zero at t = 0), ``gnss`` the antenna; the
  recording's ENU metres are placed about a WGS-84 origin (``--origin``);
- a channel no standard message carries fully goes out as ``std_msgs/Float64`` on
  ``/faultbed/<channel with dots as slashes>``, so every value of the recording is in
  the bag; the full recording metadata (scenario, seed, faults, units) is in the bag's
  ``custom_data`` (``metadata.yaml`` and the MCAP file's own metadata record).
"""

from __future__ import annotations

import json
import re
import struct
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from faultbed.detector.export.geodesy import DEFAULT_ORIGIN, check_origin, enu_to_geodetic
from faultbed.scenarios.recording import Recording, package_version

# 2024-01-01T00:00:00Z: a fixed, documented epoch so that the same recording always
# gives the same bag; ``t`` = 0 must not be stamp 0, which ROS tools treat as "unset".
DEFAULT_EPOCH_NS = 1_704_067_200 * 1_000_000_000
TYPESTORE = "ros2_jazzy"
WHEELS = ("fl", "fr", "rl", "rr")
IMU_CHANNELS = (
    *(f"imu.accel.{a}" for a in "xyz"),
    *(f"imu.gyro.{a}" for a in "xyz"),
    *(f"imu.orient.{a}" for a in ("roll", "pitch", "yaw")),
)


@dataclass(frozen=True)
class Topic:
    """One standard topic: its name, message type and the channels it needs.

    ``carries`` are the channels the message holds exactly (recoverable from the
    bag); the others in ``needs`` are only summarised and also go out raw.
    """

    name: str
    msgtype: str
    needs: tuple[str, ...]
    carries: tuple[str, ...]
    what: str


TOPICS: tuple[Topic, ...] = (
    Topic(
        "/imu/data",
        "sensor_msgs/msg/Imu",
        IMU_CHANNELS,
        IMU_CHANNELS,
        "orientation from roll/pitch/yaw (ZYX), angular velocity, linear acceleration",
    ),
    Topic(
        "/gnss/fix",
        "sensor_msgs/msg/NavSatFix",
        ("gnss.east", "gnss.north", "gnss.up", "gnss.fix", "gnss.hdop"),
        ("gnss.east", "gnss.north", "gnss.up"),
        "latitude/longitude/altitude from ENU about the origin; covariance from HDOP",
    ),
    Topic(
        "/battery",
        "sensor_msgs/msg/BatteryState",
        ("battery.voltage", "battery.current", "battery.soc", "battery.temp"),
        (),  # BatteryState's fields are float32: the exact values also go out raw
        "voltage, current (negative when discharging), percentage = soc, temperature",
    ),
    Topic(
        "/joint_states",
        "sensor_msgs/msg/JointState",
        tuple(f"wheel.{w}.{q}" for w in WHEELS for q in ("speed", "torque")),
        tuple(f"wheel.{w}.{q}" for w in WHEELS for q in ("speed", "torque")),
        "four wheel joints: position = integrated speed, velocity = speed, effort = torque",
    ),
    Topic(
        "/cmd_vel",
        "geometry_msgs/msg/Twist",
        ("cmd.v", "cmd.w"),
        ("cmd.v", "cmd.w"),
        "commanded linear.x and angular.z",
    ),
    Topic(
        "/odom",
        "nav_msgs/msg/Odometry",
        ("odom.v", "odom.w"),
        ("odom.v", "odom.w"),
        "pose integrated from odom.v / odom.w, twist = (odom.v, odom.w)",
    ),
)
LABEL_TOPIC = "/ground_truth/label"  # std_msgs/msg/Int8: 1 where any fault is active
FAULTS_TOPIC = "/ground_truth/faults"  # std_msgs/msg/String: active names joined by "+"
RAW_PREFIX = "/faultbed/"
FLOAT64 = "std_msgs/msg/Float64"
# CDR little-endian encapsulation header; a Float64's double follows at offset 0.
_CDR_LE = b"\x00\x01\x00\x00"


def load_rosbags() -> Any:
    """Import ``rosbags``; ImportError with a one-line message naming the extra."""
    try:
        import rosbags.rosbag2
        import rosbags.typesys
    except ImportError:
        raise ImportError(
            "faultbed export rosbag needs the 'rosbags' library: pip install 'faultbed[ros]'"
        ) from None
    return rosbags


def raw_topic(channel: str) -> str:
    """The ``/faultbed/...`` topic of a channel (ROS name characters only).

    Examples
    --------
    >>> raw_topic("wheel.fl.current"), raw_topic("my-sensor.1")
    ('/faultbed/wheel/fl/current', '/faultbed/my_sensor/_1')
    """
    parts = [re.sub(r"[^A-Za-z0-9_]", "_", p) or "_" for p in channel.split(".")]
    parts = [f"_{p}" if p[0].isdigit() else p for p in parts]
    return RAW_PREFIX + "/".join(parts)


def plan(channels: tuple[str, ...]) -> tuple[list[Topic], list[str]]:
    """The standard topics a recording with ``channels`` gets, and its raw channels.

    A standard topic is written when all the channels it needs are present; every
    channel no written topic carries exactly goes out raw.

    Examples
    --------
    >>> topics, raw = plan(("cmd.v", "cmd.w", "gnss.sats"))
    >>> [t.name for t in topics], raw
    (['/cmd_vel'], ['gnss.sats'])
    """
    present = set(channels)
    topics = [t for t in TOPICS if set(t.needs) <= present]
    carried = {c for t in topics for c in t.carries}
    raw = [c for c in channels if c not in carried]
    names = [raw_topic(c) for c in raw]
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise ValueError(f"channels {[c for c in raw if raw_topic(c) == dup]} share topic {dup}")
    return topics, raw


def stamps_ns(t: np.ndarray, epoch_ns: int) -> np.ndarray:
    """Nanosecond stamps ``epoch + t`` (int64), t rounded to the nanosecond.

    Examples
    --------
    >>> stamps_ns(np.array([0.0, 0.02]), 10**9).tolist()
    [1000000000, 1020000000]
    """
    return np.int64(epoch_ns) + np.rint(np.asarray(t, np.float64) * 1e9).astype(np.int64)


def quaternion_from_rpy(
    roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Unit quaternions (x, y, z, w) of ZYX Euler angles (the IMU's convention).

    Examples
    --------
    >>> [round(float(v), 6) for v in quaternion_from_rpy(0.0, 0.0, np.pi / 2)]
    [0.0, 0.0, 0.707107, 0.707107]
    """
    cr, sr = np.cos(np.asarray(roll) / 2), np.sin(np.asarray(roll) / 2)
    cp, sp = np.cos(np.asarray(pitch) / 2), np.sin(np.asarray(pitch) / 2)
    cy, sy = np.cos(np.asarray(yaw) / 2), np.sin(np.asarray(yaw) / 2)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def integrate(rate: np.ndarray, dt: float) -> np.ndarray:
    """Explicit Euler integral: value k is the sum of ``rate[j] * dt`` for j < k.

    Examples
    --------
    >>> integrate(np.array([1.0, 2.0, 3.0]), 0.5).tolist()
    [0.0, 0.5, 1.5]
    """
    out = np.zeros(len(rate), dtype=np.float64)
    np.cumsum(np.asarray(rate, np.float64)[:-1] * dt, out=out[1:])
    return out


def odometry_pose(v: np.ndarray, w: np.ndarray, dt: float) -> tuple[np.ndarray, ...]:
    """Planar pose (x, y, heading) in the ``odom`` frame from forward speed and yaw rate.

    Explicit Euler from the zero pose: heading_k = sum_{j<k} w_j dt,
    x_k = sum_{j<k} v_j cos(heading_j) dt, y likewise with sin.

    Examples
    --------
    >>> x, y, th = odometry_pose(np.ones(3), np.zeros(3), 0.5)
    >>> x.tolist(), y.tolist(), th.tolist()
    ([0.0, 0.5, 1.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    """
    th = integrate(w, dt)
    return integrate(v * np.cos(th), dt), integrate(v * np.sin(th), dt), th


def gnss_sigma_per_hdop(meta: dict[str, Any]) -> tuple[float, float]:
    """Horizontal and vertical position s.d. per unit HDOP (m) of the recording's receiver.

    The simulated receiver's error s.d. is ``horizontal_sd`` (``vertical_sd``) at
    ``hdop_nominal`` and scales with HDOP; the defaults are :class:`faultbed.sim.gnss.GnssParams`'.
    """
    from faultbed.sim.gnss import GnssParams

    p = GnssParams()
    g = (meta.get("robot") or {}).get("gnss") or {}

    def num(key: str, default: float) -> float:
        v = g.get(key, default)
        return float(v) if isinstance(v, int | float) and np.isfinite(v) and v > 0 else default

    nominal = num("hdop_nominal", p.hdop_nominal)
    return num("horizontal_sd", p.horizontal_sd) / nominal, num(
        "vertical_sd", p.vertical_sd
    ) / nominal


def bag_metadata(
    rec: Recording,
    origin: tuple[float, float, float],
    epoch_ns: int,
    source: str,
    topics: list[Topic],
    raw: list[str],
) -> dict[str, str]:
    """The bag's ``custom_data``: string keys and values (JSON where structured)."""
    lat, lon, alt = origin
    plan_doc = {t.name: {"type": t.msgtype, "channels": list(t.needs)} for t in topics}
    plan_doc.update({raw_topic(c): {"type": FLOAT64, "channels": [c]} for c in raw})
    return {
        "faultbed.format": "faultbed.rosbag",
        "faultbed.format_version": "1",
        "faultbed.version": package_version(),
        "faultbed.source": source,
        "faultbed.scenario": json.dumps(rec.meta.get("scenario"), sort_keys=True),
        "faultbed.seed": json.dumps(rec.meta.get("seed")),
        "faultbed.faults": json.dumps(rec.fault_windows, sort_keys=True),
        "faultbed.origin": json.dumps(
            {"datum": "WGS-84", "latitude_deg": lat, "longitude_deg": lon, "height_m": alt}
        ),
        "faultbed.epoch_ns": str(int(epoch_ns)),
        "faultbed.time": "stamp = epoch_ns + round(t * 1e9) for every message of sample t",
        "faultbed.topics": json.dumps(plan_doc),
        "faultbed.recording": json.dumps(rec.meta, sort_keys=True),
    }


def write_rosbag(
    rec: Recording,
    bag: Path,
    *,
    origin: tuple[float, float, float] = DEFAULT_ORIGIN,
    epoch_ns: int = DEFAULT_EPOCH_NS,
    source: str = "",
    on_progress: Callable[[int], None] | None = None,
) -> Path:
    """Write ``rec`` as a ROS 2 bag folder ``bag`` (which must not exist yet).

    Parameters
    ----------
    rec : Recording
        The recording.
    bag : Path
        The bag folder to create (``metadata.yaml`` and ``<name>.mcap`` inside).
    origin : (float, float, float)
        WGS-84 latitude, longitude (degrees) and height (m) of the ENU origin.
    epoch_ns : int
        Stamp of t = 0, nanoseconds since the Unix epoch.
    source : str
        Recorded in the metadata as where the bag came from.
    on_progress : callable, optional
        Called with the number of samples written since the last call.

    Returns
    -------
    Path
        ``bag``.
    """
    rosbags = load_rosbags()
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    origin = check_origin(origin)
    if rec.n_samples == 0:
        raise ValueError(f"{source or bag}: the recording has no samples")
    if not 0 <= epoch_ns <= 2**62:
        raise ValueError(f"epoch {epoch_ns} ns is outside the range of ROS time")
    ts = get_typestore(Stores(TYPESTORE))
    ty = ts.types
    topics, raw = plan(rec.channels)
    n = rec.n_samples
    dt = 1.0 / rec.sample_rate_hz
    stamps = stamps_ns(rec.t, epoch_ns)
    c = {name: rec.channel(name) for name in rec.channels}

    Time, Header = ty["builtin_interfaces/msg/Time"], ty["std_msgs/msg/Header"]
    Vec, Quat = ty["geometry_msgs/msg/Vector3"], ty["geometry_msgs/msg/Quaternion"]
    Twist = ty["geometry_msgs/msg/Twist"]
    zeros9 = np.zeros(9)
    builders: list[tuple[str, Callable[[int, Any], Any]]] = []
    names = {t.name for t in topics}

    if "/imu/data" in names:
        Imu = ty["sensor_msgs/msg/Imu"]
        q = np.stack(quaternion_from_rpy(*(c[f"imu.orient.{a}"] for a in ("roll", "pitch", "yaw"))))
        acc = np.stack([c[f"imu.accel.{a}"] for a in "xyz"])
        gyr = np.stack([c[f"imu.gyro.{a}"] for a in "xyz"])

        def imu(k: int, h: Any) -> Any:
            return Imu(
                header=h("base_link"),
                orientation=Quat(x=q[0, k], y=q[1, k], z=q[2, k], w=q[3, k]),
                orientation_covariance=zeros9,
                angular_velocity=Vec(x=gyr[0, k], y=gyr[1, k], z=gyr[2, k]),
                angular_velocity_covariance=zeros9,
                linear_acceleration=Vec(x=acc[0, k], y=acc[1, k], z=acc[2, k]),
                linear_acceleration_covariance=zeros9,
            )

        builders.append(("/imu/data", imu))

    if "/gnss/fix" in names:
        Fix, Status = ty["sensor_msgs/msg/NavSatFix"], ty["sensor_msgs/msg/NavSatStatus"]
        lat, lon, alt = enu_to_geodetic(c["gnss.east"], c["gnss.north"], c["gnss.up"], origin)
        sh, sv = gnss_sigma_per_hdop(rec.meta)
        fix, hdop = c["gnss.fix"], c["gnss.hdop"]
        has_fix = (fix > 0) & np.isfinite(fix)
        has_cov = has_fix & np.isfinite(hdop) & (hdop > 0)
        var_h, var_v = (sh * hdop) ** 2, (sv * hdop) ** 2

        def gnss(k: int, h: Any) -> Any:
            if has_cov[k]:
                cov = np.array([var_h[k], 0, 0, 0, var_h[k], 0, 0, 0, var_v[k]], np.float64)
                ctype = Fix.COVARIANCE_TYPE_APPROXIMATED
            else:
                cov, ctype = zeros9, Fix.COVARIANCE_TYPE_UNKNOWN
            return Fix(
                header=h("gnss"),
                status=Status(
                    status=Status.STATUS_FIX if has_fix[k] else Status.STATUS_NO_FIX,
                    service=Status.SERVICE_GPS,
                ),
                latitude=lat[k],
                longitude=lon[k],
                altitude=alt[k],
                position_covariance=cov,
                position_covariance_type=ctype,
            )

        builders.append(("/gnss/fix", gnss))

    if "/battery" in names:
        Bat = ty["sensor_msgs/msg/BatteryState"]
        cap = (rec.meta.get("robot") or {}).get("battery", {}).get("capacity_ah")
        cap = float(cap) if isinstance(cap, int | float) else float("nan")
        volt, cur, soc, temp = (c[f"battery.{q}"] for q in ("voltage", "current", "soc", "temp"))
        status = np.where(
            cur > 0,
            Bat.POWER_SUPPLY_STATUS_DISCHARGING,
            np.where(
                cur < 0, Bat.POWER_SUPPLY_STATUS_CHARGING, Bat.POWER_SUPPLY_STATUS_NOT_CHARGING
            ),
        ).astype(np.uint8)
        empty = np.zeros(0, np.float32)

        def battery(k: int, h: Any) -> Any:
            return Bat(
                header=h("base_link"),
                voltage=float(volt[k]),
                temperature=float(temp[k]),
                current=-float(cur[k]),  # ROS: negative while discharging
                charge=float(soc[k]) * cap,
                capacity=cap,
                design_capacity=cap,
                percentage=float(soc[k]),
                power_supply_status=int(status[k]),
                power_supply_health=Bat.POWER_SUPPLY_HEALTH_UNKNOWN,
                power_supply_technology=Bat.POWER_SUPPLY_TECHNOLOGY_LION,
                present=True,
                cell_voltage=empty,
                cell_temperature=empty,
                location="",
                serial_number="",
            )

        builders.append(("/battery", battery))

    if "/joint_states" in names:
        Joint = ty["sensor_msgs/msg/JointState"]
        joints = [f"wheel_{w}_joint" for w in WHEELS]
        speed = np.stack([c[f"wheel.{w}.speed"] for w in WHEELS], axis=1)
        pos = np.stack([integrate(speed[:, i], dt) for i in range(len(WHEELS))], axis=1)
        eff = np.stack([c[f"wheel.{w}.torque"] for w in WHEELS], axis=1)

        def joint_states(k: int, h: Any) -> Any:
            return Joint(
                header=h("base_link"),
                name=joints,
                position=pos[k].copy(),
                velocity=speed[k].copy(),
                effort=eff[k].copy(),
            )

        builders.append(("/joint_states", joint_states))

    if "/cmd_vel" in names:
        cv, cw = c["cmd.v"], c["cmd.w"]

        def cmd_vel(k: int, h: Any) -> Any:
            return Twist(linear=Vec(x=cv[k], y=0.0, z=0.0), angular=Vec(x=0.0, y=0.0, z=cw[k]))

        builders.append(("/cmd_vel", cmd_vel))

    if "/odom" in names:
        Odom = ty["nav_msgs/msg/Odometry"]
        Pose, PoseCov = ty["geometry_msgs/msg/Pose"], ty["geometry_msgs/msg/PoseWithCovariance"]
        TwistCov, Point = ty["geometry_msgs/msg/TwistWithCovariance"], ty["geometry_msgs/msg/Point"]
        ov, ow = c["odom.v"], c["odom.w"]
        px, py, th = odometry_pose(ov, ow, dt)
        qz, qw = np.sin(th / 2), np.cos(th / 2)
        zeros36 = np.zeros(36)

        def odom(k: int, h: Any) -> Any:
            return Odom(
                header=h("odom"),
                child_frame_id="base_link",
                pose=PoseCov(
                    pose=Pose(
                        position=Point(x=px[k], y=py[k], z=0.0),
                        orientation=Quat(x=0.0, y=0.0, z=qz[k], w=qw[k]),
                    ),
                    covariance=zeros36,
                ),
                twist=TwistCov(
                    twist=Twist(
                        linear=Vec(x=ov[k], y=0.0, z=0.0), angular=Vec(x=0.0, y=0.0, z=ow[k])
                    ),
                    covariance=zeros36,
                ),
            )

        builders.append(("/odom", odom))

    Int8, String = ty["std_msgs/msg/Int8"], ty["std_msgs/msg/String"]
    label = rec.label.tolist()
    fault = rec.fault
    # Float64 messages are the most numerous: their CDR bytes are the header plus the
    # little-endian double, built directly rather than through the generic serializer.
    raw_cols = [np.ascontiguousarray(c[name], dtype="<f8") for name in raw]
    pack = struct.Struct("<d").pack

    bag = Path(bag)
    try:
        writer = Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP)
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        for key, value in bag_metadata(rec, origin, epoch_ns, source, topics, raw).items():
            writer.set_custom_data(key, value)
        writer.open()
    except rosbags.rosbag2.WriterError as exc:
        raise OSError(f"{bag}: {exc}") from None
    try:
        types = {t.name: t.msgtype for t in topics}
        conns = [
            (writer.add_connection(n, types[n], typestore=ts), types[n], b) for n, b in builders
        ]
        c_label = writer.add_connection(LABEL_TOPIC, "std_msgs/msg/Int8", typestore=ts)
        c_fault = writer.add_connection(FAULTS_TOPIC, "std_msgs/msg/String", typestore=ts)
        c_raw = [writer.add_connection(raw_topic(r), FLOAT64, typestore=ts) for r in raw]
        serialize = ts.serialize_cdr
        done = 0
        for k in range(n):
            ns = int(stamps[k])
            stamp = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

            def header(frame: str, stamp: Any = stamp) -> Any:
                return Header(stamp=stamp, frame_id=frame)

            for conn, msgtype, build in conns:
                writer.write(conn, ns, serialize(build(k, header), msgtype))
            writer.write(c_label, ns, serialize(Int8(data=label[k]), "std_msgs/msg/Int8"))
            writer.write(c_fault, ns, serialize(String(data=fault[k]), "std_msgs/msg/String"))
            for conn, col in zip(c_raw, raw_cols, strict=True):
                writer.write(conn, ns, _CDR_LE + pack(col[k]))
            done += 1
            if on_progress is not None and done == 1000:
                on_progress(done)
                done = 0
        if on_progress is not None and done:
            on_progress(done)
        writer.close()
    except BaseException:
        writer.abort()
        raise
    return bag
