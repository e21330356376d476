"""``faultbed export rosbag | csv | tsb-ad``: read back with the other tool, compare all."""

from __future__ import annotations

import json
import math
import sys

import numpy as np
import pandas as pd
import pytest
from faultbed.detector.export import rosbag as rb
from faultbed.detector.export.geodesy import DEFAULT_ORIGIN, enu_to_geodetic, geodetic_to_enu
from faultbed.detector.export.tables import hold_nan
from faultbed.scenarios.mission import MissionSpec, simulate
from faultbed.scenarios.recording import Recording
from faultbed.sim.imu import quat_to_euler

from tests.cli_helpers import DrainWindow, run_cli


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A 6 s mission with two overlapping faults and a GNSS outage (NaN position)."""
    faults = [DrainWindow("drain-a", 2.0, 4.0), DrainWindow("drain-b", 3.0, 5.0)]
    rec = simulate(MissionSpec(duration_s=6.0), 5, faults=faults, scenario={"name": "exp"})
    data = rec.data.copy()
    col = {c: i for i, c in enumerate(rec.channels)}
    for c in ("gnss.east", "gnss.north", "gnss.up", "gnss.speed", "gnss.course"):
        data[100:160, col[c]] = np.nan
    data[100:160, col["gnss.fix"]] = 0.0
    data[100:130, col["gnss.hdop"]] = np.nan  # what a receiver without a fix reports
    data[130:160, col["gnss.hdop"]] = 99.0
    rec = Recording(rec.t, data, rec.channels, rec.label, rec.fault, rec.meta)
    path = tmp_path_factory.mktemp("rec") / "mission.parquet"
    rec.write(path)
    return path, Recording.read(path)


def same(a, b, **kw):
    """Equal arrays with NaN where NaN (tolerances only where given)."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    assert a.shape == b.shape
    assert np.array_equal(np.isnan(a), np.isnan(b))
    ok = ~np.isnan(a)
    if kw:
        np.testing.assert_allclose(a[ok], b[ok], **kw)
    else:
        assert np.array_equal(a[ok], b[ok])


def read_bag(bag):
    """Every message of the bag, deserialised, by topic: (log times, header stamps, msgs)."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    out: dict[str, tuple[list[int], list[int | None], list]] = {}
    with Reader(bag) as r:
        conns = {c.topic: c for c in r.connections}
        for conn, t, raw in r.messages():
            m = ts.deserialize_cdr(raw, conn.msgtype)
            h = getattr(m, "header", None)
            stamp = None if h is None else h.stamp.sec * 1_000_000_000 + h.stamp.nanosec
            logs, stamps, msgs = out.setdefault(conn.topic, ([], [], []))
            logs.append(t)
            stamps.append(stamp)
            msgs.append(m)
    from ruamel.yaml import YAML  # rosbags' own YAML library

    info = YAML(typ="safe").load((bag / "metadata.yaml").read_text())
    info = info["rosbag2_bagfile_information"]
    return conns, out, info["custom_data"], info


def mcap_summary(path):
    """Parse an MCAP file's header, footer and summary with the spec alone (no library).

    Returns the profile, the schemas (name, encoding, definition), the channels
    (topic, schema name, message encoding), the message count and the data section's
    metadata records: what Foxglove and PlotJuggler rely on to open a file.
    """
    import struct

    raw = path.read_bytes()
    magic = b"\x89MCAP0\r\n"
    assert raw[:8] == magic and raw[-8:] == magic

    def string(buf, at):
        (n,) = struct.unpack_from("<I", buf, at)
        return buf[at + 4 : at + 4 + n].decode(), at + 4 + n

    def records(buf, at, end):
        while at < end:
            op, n = struct.unpack_from("<BQ", buf, at)
            yield op, buf[at + 9 : at + 9 + n]
            at += 9 + n

    op, header = next(records(raw, 8, len(raw)))
    assert op == 0x01
    profile, _ = string(header, 0)
    op, n = struct.unpack_from("<BQ", raw, len(raw) - 8 - 29)
    assert op == 0x02 and n == 20
    summary_start, offsets_start = struct.unpack_from("<QQ", raw, len(raw) - 8 - 20)
    schemas, channels, count = {}, [], None
    for op, body in records(raw, summary_start, offsets_start):
        if op == 0x03:
            (sid,) = struct.unpack_from("<H", body, 0)
            name, at = string(body, 2)
            encoding, at = string(body, at)
            definition, _ = string(body, at)
            schemas[sid] = (name, encoding, definition)
        elif op == 0x04:
            _, sid = struct.unpack_from("<HH", body, 0)
            topic, at = string(body, 4)
            encoding, _ = string(body, at)
            channels.append((topic, schemas[sid][0], encoding))
        elif op == 0x0B:
            (count,) = struct.unpack_from("<Q", body, 0)
    meta = {}
    for op, body in records(raw, 8, summary_start):
        if op == 0x0C:
            name, at = string(body, 0)
            (size,) = struct.unpack_from("<I", body, at)
            at += 4
            end, pairs = at + size, {}
            while at < end:
                key, at = string(body, at)
                pairs[key], at = string(body, at)
            meta[name] = pairs
    return profile, list(schemas.values()), channels, count, meta


def test_geodesy_matches_textbook_distances_and_inverts():
    # One degree of latitude is 110,574 m at the equator, one of longitude 111,320 m.
    lat, lon, _ = enu_to_geodetic(np.array([1000.0]), np.array([1000.0]), np.zeros(1), (0, 0, 0))
    assert abs(lat[0] - 1000.0 / 110574.3) < 1e-7 and abs(lon[0] - 1000.0 / 111319.5) < 1e-7
    rng = np.random.default_rng(0)
    e, n, u = rng.uniform(-3000, 3000, (3, 200))
    back = geodetic_to_enu(*enu_to_geodetic(e, n, u, DEFAULT_ORIGIN), DEFAULT_ORIGIN)
    for a, b in zip(back, (e, n, u), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-7)


@pytest.mark.exact
def test_rosbag_round_trips_every_value_and_timestamp(recording, tmp_path, capsys):
    path, rec = recording
    code, out, err = run_cli(
        capsys, "export", "rosbag", "-q", str(path), "--out", str(tmp_path), "--epoch", "1e9"
    )
    assert code == 0, err
    bag = tmp_path / "mission"
    assert out.strip() == str(bag)
    assert (bag / "mission.mcap").read_bytes()[:8] == b"\x89MCAP0\r\n"
    conns, msgs, custom, info = read_bag(bag)
    assert info["storage_identifier"] == "mcap"
    n = rec.n_samples
    expected = [10**18 + 20_000_000 * k for k in range(n)]  # 1e9 s = 2001-09-09
    for topic, (logs, stamps, _) in msgs.items():
        assert logs == expected, topic
        assert stamps == expected or all(s is None for s in stamps), topic
        assert conns[topic].ext.serialization_format == "cdr"
    c = rec.channel
    mtypes = {t: conns[t].msgtype for t in conns}
    assert mtypes["/imu/data"] == "sensor_msgs/msg/Imu"
    assert mtypes["/gnss/fix"] == "sensor_msgs/msg/NavSatFix"
    assert mtypes["/battery"] == "sensor_msgs/msg/BatteryState"
    assert mtypes["/joint_states"] == "sensor_msgs/msg/JointState"
    assert mtypes["/cmd_vel"] == "geometry_msgs/msg/Twist"
    assert mtypes["/odom"] == "nav_msgs/msg/Odometry"

    imu = msgs["/imu/data"][2]
    for axis in "xyz":
        same([getattr(m.linear_acceleration, axis) for m in imu], c(f"imu.accel.{axis}"))
        same([getattr(m.angular_velocity, axis) for m in imu], c(f"imu.gyro.{axis}"))
    rpy = np.array([quat_to_euler(m.orientation.w, m.orientation.x, m.orientation.y,
                                  m.orientation.z) for m in imu])  # fmt: skip
    for i, a in enumerate(("roll", "pitch", "yaw")):
        d = np.angle(np.exp(1j * (rpy[:, i] - c(f"imu.orient.{a}"))))
        assert np.abs(d).max() < 1e-9
    assert {m.header.frame_id for m in imu} == {"base_link"}

    fix = msgs["/gnss/fix"][2]
    e, nn, u = geodetic_to_enu(
        np.array([m.latitude for m in fix]),
        np.array([m.longitude for m in fix]),
        np.array([m.altitude for m in fix]),
        DEFAULT_ORIGIN,
    )
    same(e, c("gnss.east"), atol=1e-6)
    same(nn, c("gnss.north"), atol=1e-6)
    same(u, c("gnss.up"), atol=1e-6)
    status = np.array([m.status.status for m in fix])
    assert np.array_equal(status == -1, c("gnss.fix") == 0) and set(status) == {-1, 0}
    sh = 1.2 / 0.8  # the receiver's horizontal s.d. per unit HDOP
    cov = np.array([m.position_covariance for m in fix])
    has = c("gnss.fix") > 0
    np.testing.assert_allclose(cov[has, 0], (sh * c("gnss.hdop")[has]) ** 2, rtol=1e-12)
    np.testing.assert_allclose(cov[has, 4], cov[has, 0], rtol=0)
    assert np.all(cov[~has] == 0)
    ctype = np.array([m.position_covariance_type for m in fix])
    assert set(ctype[has]) == {1} and set(ctype[~has]) == {0}

    bat = msgs["/battery"][2]
    f32 = np.float32
    same([m.voltage for m in bat], c("battery.voltage").astype(f32))
    same([m.current for m in bat], (-c("battery.current")).astype(f32))
    same([m.percentage for m in bat], c("battery.soc").astype(f32))
    same([m.temperature for m in bat], c("battery.temp").astype(f32))
    assert {m.power_supply_status for m in bat} <= {1, 2, 3}

    js = msgs["/joint_states"][2]
    assert list(js[0].name) == [f"wheel_{w}_joint" for w in ("fl", "fr", "rl", "rr")]
    for i, w in enumerate(("fl", "fr", "rl", "rr")):
        speed = c(f"wheel.{w}.speed")
        same([m.velocity[i] for m in js], speed)
        same([m.effort[i] for m in js], c(f"wheel.{w}.torque"))
        pos = [0.0]
        for s in speed[:-1]:
            pos.append(pos[-1] + s * 0.02)
        same([m.position[i] for m in js], pos, rtol=1e-12, atol=1e-12)

    cmd = msgs["/cmd_vel"][2]
    same([m.linear.x for m in cmd], c("cmd.v"))
    same([m.angular.z for m in cmd], c("cmd.w"))

    odom = msgs["/odom"][2]
    same([m.twist.twist.linear.x for m in odom], c("odom.v"))
    same([m.twist.twist.angular.z for m in odom], c("odom.w"))
    x = y = th = 0.0
    for k, m in enumerate(odom):
        p, q = m.pose.pose.position, m.pose.pose.orientation
        assert abs(p.x - x) < 1e-9 and abs(p.y - y) < 1e-9
        assert abs(math.atan2(q.z, q.w) * 2 - th) < 1e-9
        x += c("odom.v")[k] * math.cos(th) * 0.02
        y += c("odom.v")[k] * math.sin(th) * 0.02
        th += c("odom.w")[k] * 0.02
    assert odom[0].header.frame_id == "odom" and odom[0].child_frame_id == "base_link"

    assert [m.data for m in msgs["/ground_truth/label"][2]] == rec.label.tolist()
    faults = [m.data for m in msgs["/ground_truth/faults"][2]]
    assert faults == list(rec.fault) and "drain-a+drain-b" in faults

    # Every channel is in the bag at full precision, raw where no standard message has it.
    topics, raw = rb.plan(rec.channels)
    exact = {ch for t in topics for ch in t.carries} | set(raw)
    assert exact == set(rec.channels)
    assert "battery.voltage" in raw and "gnss.hdop" in raw and "wheel.fl.current" in raw
    for ch in raw:
        same([m.data for m in msgs[rb.raw_topic(ch)][2]], c(ch))

    assert json.loads(custom["faultbed.recording"]) == rec.meta
    assert json.loads(custom["faultbed.scenario"]) == {"name": "exp"}
    origin = json.loads(custom["faultbed.origin"])
    assert (origin["latitude_deg"], origin["longitude_deg"], origin["height_m"]) == DEFAULT_ORIGIN
    assert custom["faultbed.epoch_ns"] == str(10**18)
    assert [f["name"] for f in json.loads(custom["faultbed.faults"])] == ["drain-a", "drain-b"]


def test_rosbag_mcap_file_is_what_foxglove_and_plotjuggler_read(recording, tmp_path, capsys):
    path, rec = recording
    assert run_cli(capsys, "export", "rosbag", "-q", str(path), "--out", str(tmp_path))[0] == 0
    profile, schemas, channels, count, meta = mcap_summary(tmp_path / "mission" / "mission.mcap")
    assert profile == "ros2"
    assert {enc for _, enc, _ in schemas} == {"ros2msg"}
    assert {enc for _, _, enc in channels} == {"cdr"}
    by_topic = {topic: name for topic, name, _ in channels}
    assert by_topic["/gnss/fix"] == "sensor_msgs/msg/NavSatFix"
    assert by_topic["/ground_truth/label"] == "std_msgs/msg/Int8"
    imu_def = next(d for name, _, d in schemas if name == "sensor_msgs/msg/Imu")
    assert "geometry_msgs/Quaternion orientation" in imu_def and "MSG: std_msgs/Header" in imu_def
    assert count == rec.n_samples * len(channels)
    assert "faultbed.origin" in meta["rosbag2"]["serialized_metadata"]


def test_rosbag_origin_and_default_epoch(recording, tmp_path, capsys):
    path, rec = recording
    code, _, err = run_cli(
        capsys, "export", "rosbag", "-q", str(path), "--out", str(tmp_path),
        "--origin", "-33.9,18.4,10",
    )  # fmt: skip
    assert code == 0, err
    _, msgs, custom, _ = read_bag(tmp_path / "mission")
    assert msgs["/imu/data"][0][0] == rb.DEFAULT_EPOCH_NS
    fix = msgs["/gnss/fix"][2][0]
    assert abs(fix.latitude - (-33.9)) < 0.01 and abs(fix.longitude - 18.4) < 0.01
    e, n, _ = geodetic_to_enu(fix.latitude, fix.longitude, fix.altitude, (-33.9, 18.4, 10.0))
    assert abs(e - rec.channel("gnss.east")[0]) < 1e-6
    assert abs(n - rec.channel("gnss.north")[0]) < 1e-6
    assert json.loads(custom["faultbed.origin"])["latitude_deg"] == -33.9


@pytest.mark.exact
def test_rosbag_refuses_existing_output_and_replaces_it_with_force(recording, tmp_path, capsys):
    path, _ = recording
    bag = tmp_path / "mission"
    bag.mkdir()
    (bag / "keep.txt").write_text("mine")
    code, _, err = run_cli(capsys, "export", "rosbag", str(path), "--out", str(tmp_path))
    assert code == 2 and "already exists" in err and "--force" in err
    assert len(err.strip().splitlines()) == 1
    assert (bag / "keep.txt").read_text() == "mine"
    code, _, _ = run_cli(
        capsys, "export", "rosbag", "-q", "--force", str(path), "--out", str(tmp_path)
    )
    assert code == 0 and not (bag / "keep.txt").exists() and (bag / "metadata.yaml").is_file()
    assert [p.name for p in tmp_path.iterdir()] == ["mission"]  # no staging left behind
    first = (bag / "mission.mcap").read_bytes()
    code, _, _ = run_cli(
        capsys, "export", "rosbag", "-q", "--force", str(path), "--out", str(tmp_path)
    )
    assert code == 0 and (bag / "mission.mcap").read_bytes() == first  # same input, same bytes


@pytest.mark.exact
def test_rosbag_failure_midway_leaves_nothing_and_keeps_the_old_bag(
    recording, tmp_path, capsys, monkeypatch
):
    path, _ = recording
    real = rb.write_rosbag

    def broken(rec, bag, **kw):
        calls = []

        def stop(done):
            calls.append(done)
            raise KeyboardInterrupt  # a Ctrl-C while writing

        kw.pop("on_progress", None)
        return real(rec, bag, on_progress=stop, **kw)

    monkeypatch.setattr(rb, "write_rosbag", broken)
    code, _, _ = run_cli(capsys, "export", "rosbag", "-q", str(path), "--out", str(tmp_path))
    assert code == 130
    assert list(tmp_path.iterdir()) == []
    monkeypatch.setattr(rb, "write_rosbag", real)
    assert run_cli(capsys, "export", "rosbag", "-q", str(path), "--out", str(tmp_path))[0] == 0
    before = (tmp_path / "mission" / "mission.mcap").read_bytes()
    monkeypatch.setattr(rb, "write_rosbag", broken)
    code, _, _ = run_cli(
        capsys, "export", "rosbag", "-q", "--force", str(path), "--out", str(tmp_path)
    )
    assert code == 130
    assert (tmp_path / "mission" / "mission.mcap").read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["mission"]


def test_export_bad_inputs_are_one_line_errors(recording, tmp_path, capsys):
    path, _ = recording
    bad = tmp_path / "bad.parquet"
    bad.write_bytes(b"PAR1 not really")
    out = tmp_path / "out"
    for verb in ("rosbag", "csv", "tsb-ad"):
        for args, needle in (
            ([str(tmp_path / "absent.parquet")], "absent.parquet: no such file"),
            ([str(bad)], "bad.parquet: not a readable Parquet file"),
            ([str(path), str(path)], "would both be exported"),
            ([str(tmp_path)], "is a directory"),
        ):
            code, _, err = run_cli(capsys, "export", verb, *args, "--out", str(out))
            assert code == 2, (verb, args, err)
            assert needle in err and len(err.strip().splitlines()) == 1, (verb, err)
            assert not out.exists() or not any(out.iterdir())
    for args, needle in (
        (["--origin", "91,0,0"], "latitude"),
        (["--origin", "1,2"], "LAT,LON,ALT"),
        (["--origin", "a,b,c"], "three numbers"),
        (["--epoch", "yesterday"], "--epoch"),
        (["--epoch", "-5"], "--epoch"),
    ):
        code, _, err = run_cli(capsys, "export", "rosbag", str(path), "--out", str(out), *args)
        assert code == 2 and needle in err and len(err.strip().splitlines()) == 1, err
    code, _, err = run_cli(capsys, "export", "rosbag", "--out", str(out))
    assert code == 2 and "FILES" in err
    rec = Recording.read(path)
    empty = Recording(rec.t[:0], rec.data[:0], rec.channels, rec.label[:0], [], rec.meta)
    empty_path = empty.write(tmp_path / "empty.parquet")
    code, _, err = run_cli(capsys, "export", "rosbag", str(empty_path), "--out", str(out))
    assert code == 2 and "empty.parquet: the recording has no samples" in err
    assert not (out / "empty").exists()


def test_rosbag_without_the_extra_names_it(recording, tmp_path, capsys, monkeypatch):
    path, _ = recording
    for mod in [m for m in sys.modules if m == "rosbags" or m.startswith("rosbags.")]:
        monkeypatch.delitem(sys.modules, mod)
    monkeypatch.setitem(sys.modules, "rosbags", None)  # makes `import rosbags` fail
    code, _, err = run_cli(capsys, "export", "rosbag", str(path), "--out", str(tmp_path / "o"))
    assert code == 2 and "faultbed[ros]" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_csv_reads_back_with_pandas_to_the_same_arrays(recording, tmp_path, capsys):
    path, rec = recording
    code, out, _ = run_cli(capsys, "export", "csv", "-q", str(path), "--out", str(tmp_path))
    assert code == 0 and out.strip() == str(tmp_path / "mission.csv")
    df = pd.read_csv(tmp_path / "mission.csv", float_precision="round_trip")
    assert list(df.columns) == ["t", *rec.channels, "label", "fault"]
    assert np.array_equal(df["t"].to_numpy(), rec.t)
    for i, ch in enumerate(rec.channels):
        same(df[ch].to_numpy(), rec.data[:, i])
    assert np.isnan(df["gnss.east"].to_numpy()[100:160]).all()
    assert np.array_equal(df["label"].to_numpy(), rec.label)
    assert df["fault"].fillna("").tolist() == list(rec.fault)
    meta = json.loads((tmp_path / "mission.meta.json").read_text())
    units = {c["name"]: c["unit"] for c in meta["channels"]}
    assert units["battery.voltage"] == "V" and meta["csv"]["columns"][0] == "t"


def test_tsb_ad_layout_reads_back_as_tsb_ad_reads_it(recording, tmp_path, capsys):
    path, rec = recording
    code, out, _ = run_cli(capsys, "export", "tsb-ad", "-q", str(path), "--out", str(tmp_path))
    first = int(np.flatnonzero(rec.label)[0])
    name = f"mission_tr_{first}_1st_{first}.csv"
    assert code == 0 and out.strip() == str(tmp_path / name)
    # TSB-AD's main.py, verbatim: drop NaN rows, every column but the last is data.
    df = pd.read_csv(tmp_path / name).dropna()
    data = df.iloc[:, 0:-1].values.astype(float)
    label = df["Label"].astype(int).to_numpy()
    assert int(name.split(".")[0].split("_")[-3]) == first
    assert list(df.columns) == [*rec.channels, "Label"]
    assert data.shape == rec.data.shape  # no row was dropped
    held = np.column_stack([hold_nan(col) for col in rec.data.T])
    np.testing.assert_allclose(data, held, rtol=1e-12, atol=0)
    assert np.array_equal(label, rec.label)
    exact = pd.read_csv(tmp_path / name, float_precision="round_trip")
    assert np.array_equal(exact.iloc[:, :-1].to_numpy(), held)
    e = rec.channel("gnss.east")
    assert np.array_equal(data[100:160, rec.channels.index("gnss.east")], np.full(60, e[99]))


def test_many_files_and_legacy_student_form(recording, tmp_path, capsys):
    path, rec = recording
    other = tmp_path / "second.parquet"
    rec.write(other)
    o = str(tmp_path / "o")
    code, out, err = run_cli(capsys, "export", "csv", str(path), str(other), "--out", o)
    assert code == 0 and len(out.strip().splitlines()) == 2
    assert "exported 2 recording(s)" in err
    code, _, err = run_cli(capsys, "export", "--out", str(tmp_path))
    assert code == 2 and "exactly one of" in err
    code, _, err = run_cli(capsys, "export", "student", str(tmp_path / "none.npz"), "--out", "x")
    assert code == 2 and "no such Student file" in err
