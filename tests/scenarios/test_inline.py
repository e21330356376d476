"""One-line faults: the grammar, the schema's checks, and generate / scenarios show."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest
from faultbed.scenarios import Recording, load_scenario
from faultbed.scenarios.inline import parse_fault_line
from faultbed.scenarios.schema import parse_scenario

from tests.cli_helpers import run_cli


@pytest.mark.parametrize(
    ("text", "entry"),
    [
        ("overload:start=60,duration=30,mass_kg=25",
         {"kind": "overload", "start": 60, "duration": 30, "parameters": {"mass_kg": 25}}),
        ("gnss_jamming:start=9.5,duration=4,profile=ramp,ramp_s=1,suppression_db=30",
         {"kind": "gnss_jamming", "start": 9.5, "duration": 4, "profile": "ramp", "ramp_s": 1,
          "parameters": {"suppression_db": 30}}),
        ("overload:start=1,duration=2,mass_kg=5,com_offset_m=[0.1, 0, -0.05]",
         {"kind": "overload", "start": 1, "duration": 2,
          "parameters": {"mass_kg": 5, "com_offset_m": [0.1, 0, -0.05]}}),
        ("sensor_freeze: start = 1 , duration = 2 , target = imu.gyro.*, name=\"a,b\"",
         {"kind": "sensor_freeze", "start": 1, "duration": 2, "target": "imu.gyro.*",
          "name": "a,b"}),
        ("encoder_dropout", {"kind": "encoder_dropout"}),
    ],
)  # fmt: skip
def test_the_grammar(text, entry):
    assert parse_fault_line(text) == entry


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("", "expected KIND:key=value"),
        ("Overload:start=1", "expected a fault kind before ':'"),
        ("overload:start=1,start=2,duration=3", "start: given twice"),
        ("overload:start", "expected key=value, got 'start'"),
        ("overload:start=", "start: no value after '='"),
        ("overload:start=1,duration=2,com_offset_m=[1, 2", "an unclosed ["),
        ("overload:start=1],duration=2", "a ']' without its '['"),
        ("overload:parameters=3", "parameters: not a key of a one-line fault"),
        ("overload:9x=1", "'9x' is not a key name"),
    ],
)
def test_malformed_lines_are_one_line_errors(text, needle):
    with pytest.raises(ValueError) as err:
        parse_fault_line(text)
    assert needle in str(err.value) and str(err.value).startswith(f"--fault {text!r}: ")


def test_a_line_is_the_same_fault_as_the_file_table():
    line = "gnss_jamming:start=90,duration=20,profile=ramp,ramp_s=10,suppression_db=30"
    inline = load_scenario("nominal").with_faults([line])
    table = {"kind": "gnss_jamming", "start": 90, "duration": 20, "profile": "ramp",
             "ramp_s": 10, "parameters": {"suppression_db": 30}}  # fmt: skip
    doc = {**load_scenario("nominal").raw, "faults": [table]}
    from_file = parse_scenario(doc, name="nominal", source="t.toml")
    assert inline.faults == from_file.faults
    assert inline.name == "nominal+gnss_jamming" and inline.raw["faults"] == [table]
    # the library's document is not changed under it
    assert "faults" not in load_scenario("nominal").raw


@pytest.mark.parametrize(
    ("line", "needle"),
    [
        ("overload:start=60,duration=30", "mass_kg: missing, 'overload' needs it"),
        ("overlaod:start=1,duration=2", "kind: unknown fault kind 'overlaod'"),
        ("overload:start=1,duration=2,mass_kg=-1", "mass_kg: expected a number > 0 (kg)"),
        ("overload:start=1,duration=2,mass_kg=3,wheels=4", "wheels: unknown parameter"),
        ("overload:start=170,duration=30,mass_kg=3", "ends after the mission"),
        ("overload:start=nan,duration=3,mass_kg=3", "start: expected a number of seconds"),
        ("sensor_freeze:start=1,duration=2,target=imu.nope.*", "matches no channel"),
        ("bearing_drag:start=1,duration=2,drag_nms=0.5", "needs a wheel target"),
        ("overload:start=1,duration=2,mass_kg=3,profile=sawtooth", "profile"),
    ],
)
def test_the_schema_checks_a_line_as_it_checks_a_file(line, needle):
    with pytest.raises(ValueError) as err:
        load_scenario("nominal").with_faults([line])
    msg = str(err.value)
    assert msg.startswith(f"--fault {line!r}: ") and needle in msg and "\n" not in msg


def test_two_lines_need_distinct_names_and_a_multi_mission_scenario_takes_none():
    a = "overload:start=1,duration=2,mass_kg=3"
    with pytest.raises(ValueError, match="name: duplicate fault name 'overload'"):
        load_scenario("nominal").with_faults([a, a])
    both = load_scenario("nominal").with_faults([a, a.replace("mass_kg", "name=b,mass_kg")])
    assert [f.name for f in both.faults] == ["overload", "b"]
    with pytest.raises(ValueError, match=r"^--fault: paper_test_set has 6 missions"):
        load_scenario("paper_test_set").with_faults([a])


@pytest.mark.exact
def test_generate_with_one_line_faults_and_their_twin(tmp_path, capsys):
    out = tmp_path / "rec"
    code, stdout, err = run_cli(
        capsys, "generate", "--scenario", "nominal", "--seed", "4", "--duration", "12",
        "--fault", "overload:start=4,duration=4,mass_kg=30", "--twin", "--out", str(out),
    )  # fmt: skip
    assert code == 0, err
    files = sorted(p.name for p in out.iterdir() if p.suffix == ".parquet")
    assert files == ["nominal+overload_seed4.parquet", "nominal+overload_seed4_twin.parquet"]
    assert (out / "nominal+overload_seed4.truth.json").is_file()  # from the twin
    assert stdout.split() == [str(out / f) for f in files]
    rec, twin = (Recording.read(out / f) for f in files)
    (w,) = rec.fault_windows
    # the line's times are the 12 s mission's own: applied after --duration
    assert (w["kind"], w["start"], w["end"]) == ("overload", 4.0, 8.0)
    assert rec.label.sum() == 200 and not twin.label.any()
    assert rec.meta["scenario"]["as_given"]["faults"][0]["parameters"] == {"mass_kg": 30}
    # the same bytes as the Python API, and the twin is the plain mission
    api = (
        load_scenario("nominal")
        .with_duration(12)
        .with_faults(["overload:start=4,duration=4,mass_kg=30"])
    )
    assert api.simulate(4).data.tobytes() == rec.data.tobytes()
    plain = load_scenario("nominal").with_duration(12).simulate(4)
    assert plain.data.tobytes() == twin.data.tobytes()
    assert not np.array_equal(rec.data, twin.data)


def test_generate_refuses_a_bad_line_before_writing(tmp_path, capsys):
    code, _, err = run_cli(
        capsys, "generate", "-s", "nominal", "--seed", "0", "--fault", "overload:start=1",
        "-o", str(tmp_path / "none"),
    )  # fmt: skip
    assert code == 2 and err.count("\n") == 1
    assert "--fault 'overload:start=1': duration: missing" in err
    assert not (tmp_path / "none").exists()


def test_scenarios_show_prints_the_file_the_lines_make(tmp_path, capsys):
    lines = ["overload:start=60,duration=30,mass_kg=25,com_offset_m=[0.1, 0, 0]",
             "sensor_freeze:start=90,duration=5,target=imu.gyro.*"]  # fmt: skip
    code, stdout, err = run_cli(
        capsys, "scenarios", "show", "nominal", *[x for line in lines for x in ("--fault", line)]
    )
    assert code == 0, err
    doc = tomllib.loads(stdout)
    path = tmp_path / "mine.toml"
    path.write_text(stdout)
    from_file = load_scenario(str(path))
    assert from_file.faults == load_scenario("nominal").with_faults(lines).faults
    assert doc["faults"][1]["target"] == "imu.gyro.*"
