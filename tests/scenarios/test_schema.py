"""Scenario TOML format: the built-in library, validation errors, twins, duration override."""

from __future__ import annotations

import itertools
import textwrap
from pathlib import Path

import pytest
from faultbed.detector.cli import main
from faultbed.scenarios.faults import Intermittent, Ramp, fault_kinds
from faultbed.scenarios.schema import LIBRARY, list_scenarios, load_scenario, parse_scenario

PAPER_KINDS = ("power_drain", "overload", "gnss_jamming")


def test_library_has_nominal_one_per_kind_paper_set_and_lifelong():
    names = set(list_scenarios())
    assert {"nominal", "paper_test_set", "lifelong"} <= names
    assert set(fault_kinds()) <= names  # one scenario per fault kind, named after it
    for kind in fault_kinds():
        s = load_scenario(kind)
        assert [f.kind for f in s.faults] == [kind]
    assert load_scenario("nominal").faults == ()


def test_every_builtin_is_valid_and_modest_except_lifelong():
    for name in list_scenarios():
        s = load_scenario(name)
        assert s.path == LIBRARY / f"{name}.toml" and s.description
        for m in s:
            limit = 4 * 3600 if name == "lifelong" else 300
            assert 0 < m.spec.duration_s <= limit
            for f in m.faults:
                assert 0 <= f.start < f.end <= m.spec.duration_s


def test_paper_test_set_two_missions_per_paper_fault_covering_part_of_each():
    s = load_scenario("paper_test_set")
    kinds = [tuple(f.kind for f in m.faults) for m in s]
    assert sorted(kinds) == sorted([(k,) for k in PAPER_KINDS for _ in range(2)])
    seeds = {m.seed(0) for m in s}
    assert len(seeds) == 6  # every mission its own random stream
    for m in s:
        (f,) = m.faults
        assert f.start > 0 and f.end <= m.spec.duration_s
        assert f.duration < 0.7 * m.spec.duration_s  # nominal stretches on both sides


def test_lifelong_chains_faults_with_recoveries():
    s = load_scenario("lifelong")
    assert s.mission.duration_s >= 3600
    faults = sorted(s.faults, key=lambda f: f.start)
    assert len({f.kind for f in faults}) >= 5
    gaps = [b.start - a.end for a, b in itertools.pairwise(faults)]
    assert sum(g > 60 for g in gaps) >= 4  # nominal recoveries between faults
    assert any(g < 0 for g in gaps)  # and at least one overlap
    assert len({f.name for f in faults}) == len(faults)


def test_twin_drops_faults_keeps_missions_and_seeds():
    s = load_scenario("paper_test_set")
    t = s.twin()
    assert t.twin_of and not s.twin_of
    assert [m.name for m in t] == [m.name for m in s]
    assert [m.seed(5) for m in t] == [m.seed(5) for m in s]
    assert [m.spec for m in t] == [m.spec for m in s]
    assert all(m.faults == () for m in t)
    assert t.metadata(t.missions[0])["twin"] is True


def test_with_duration_rescales_windows_onto_the_sample_grid():
    s = load_scenario("lifelong")
    short = s.with_duration(360.0)
    factor = 360.0 / s.mission.duration_s
    assert short.mission.duration_s == 360.0 and short.duration_override == 360.0
    for old, new in zip(s.faults, short.faults, strict=True):
        assert new.start == pytest.approx(old.start * factor, abs=0.011)
        assert new.duration == pytest.approx(old.duration * factor, abs=0.011)
        assert round(new.start * 50) == pytest.approx(new.start * 50, abs=1e-9)
        assert new.end <= 360.0 + 1e-9
        if isinstance(old.profile, Intermittent):
            # The period is rescaled like the window (it was kept once, a bug); duty kept.
            assert new.profile.duty == old.profile.duty
            assert new.profile.period_s == pytest.approx(
                max(old.profile.period_s * factor, 0.02 / old.profile.duty), abs=0.021
            )
            assert new.profile.duty * new.profile.period_s >= 0.02 - 1e-9
        if isinstance(old.profile, Ramp):
            assert new.profile.ramp_s == pytest.approx(old.profile.ramp_s * factor, abs=0.011)
    # Extremely short: every window still holds at least one sample inside the mission.
    tiny = s.with_duration(1.0)
    assert all(f.duration >= 0.02 and f.end <= 1.0 + 1e-9 for f in tiny.faults)
    for bad in (0.0, -5.0, float("nan"), "10"):
        with pytest.raises(ValueError, match="duration"):
            s.with_duration(bad)


def test_load_by_path_and_unknown_name(tmp_path):
    p = tmp_path / "mine.toml"
    p.write_text((LIBRARY / "overload.toml").read_text())
    s = load_scenario(str(p))
    assert s.name == "mine" and s.path == p and s.raw["faults"][0]["kind"] == "overload"
    assert load_scenario(p).faults[0].mass_kg == 35.0
    with pytest.raises(ValueError) as err:
        load_scenario("no_such_scenario")
    assert "unknown scenario 'no_such_scenario'" in str(err.value)
    assert all(n in str(err.value) for n in list_scenarios())
    with pytest.raises(OSError, match=r"missing\.toml: no such scenario file"):
        load_scenario(tmp_path / "missing.toml")
    with pytest.raises(OSError, match="is a directory"):
        load_scenario(str(tmp_path) + "/")


def test_multi_mission_overrides_and_seed_offsets():
    doc = {
        "mission": {"duration_s": 40, "cruise_speed": 1.0},
        "missions": [
            {"name": "a", "faults": []},
            {
                "name": "b",
                "seed_offset": 7,
                "mission": {"duration_s": 20},
                "faults": [
                    {
                        "kind": "power_drain",
                        "start": 5,
                        "duration": 10,
                        "parameters": {"resistance_ohm": 4},
                    }
                ],
            },
            {"name": "c"},
        ],
    }
    s = parse_scenario(doc, name="multi", source="multi.toml")
    a, b, c = s.missions
    assert (a.spec.duration_s, b.spec.duration_s, b.spec.cruise_speed) == (40, 20, 1.0)
    assert (a.seed(3), b.seed(3), c.seed(3)) == (3, 10, 2003)
    assert s.get("b") is b and s.get(2) is c
    with pytest.raises(ValueError, match="has 3 missions"):
        _ = s.faults
    with pytest.raises(ValueError, match="no mission 'z'"):
        s.get("z")


BASE = """
[mission]
duration_s = 60.0
"""

# (TOML body, text the one-line error must contain after the file name)
INVALID = {
    "unknown_kind": (
        '[[faults]]\nkind = "warp"\nstart = 1\nduration = 2\n',
        "faults[0].kind: unknown fault kind 'warp'; known kinds: battery_ageing",
    ),
    "negative_duration": (
        '[[faults]]\nkind = "power_drain"\nstart = 1\nduration = -2\n'
        "[faults.parameters]\nresistance_ohm = 5\n",
        "faults[0].duration: expected > 0 seconds, got -2",
    ),
    "past_end": (
        '[[faults]]\nkind = "power_drain"\nstart = 50\nduration = 20\n'
        "[faults.parameters]\nresistance_ohm = 5\n",
        "faults[0]: window 50..70 s ends after the mission (expected start + duration "
        "<= duration_s = 60)",
    ),
    "unknown_wheel": (
        '[[faults]]\nkind = "bearing_drag"\ntarget = "middle"\nstart = 1\nduration = 2\n'
        "[faults.parameters]\ndrag_nms = 0.3\n",
        "faults[0].target: unknown wheel 'middle'; expected one of fl, fr, rl, rr",
    ),
    "unknown_profile": (
        '[[faults]]\nkind = "power_drain"\nstart = 1\nduration = 2\nprofile = "sudden"\n'
        "[faults.parameters]\nresistance_ohm = 5\n",
        "faults[0].profile: unknown profile 'sudden'; expected one of abrupt, ramp, intermittent",
    ),
    "ramp_without_time": (
        '[[faults]]\nkind = "power_drain"\nstart = 1\nduration = 2\nprofile = "ramp"\n'
        "[faults.parameters]\nresistance_ohm = 5\n",
        "faults[0].ramp_s: missing, profile 'ramp' needs ramp_s",
    ),
    "bad_duty": (
        '[[faults]]\nkind = "power_drain"\nstart = 1\nduration = 2\n'
        'profile = "intermittent"\nperiod_s = 1\nduty = 1.5\n'
        "[faults.parameters]\nresistance_ohm = 5\n",
        "faults[0].duty: expected a fraction in (0, 1], got 1.5",
    ),
    "missing_parameter": (
        '[[faults]]\nkind = "overload"\nstart = 1\nduration = 2\n',
        "faults[0].parameters.mass_kg: missing, 'overload' needs it",
    ),
    "wrong_type": (
        '[[faults]]\nkind = "overload"\nstart = 1\nduration = 2\n'
        '[faults.parameters]\nmass_kg = "heavy"\n',
        "faults[0].parameters.mass_kg: expected a number > 0 (kg), got 'heavy'",
    ),
    "wrong_type_start": (
        '[[faults]]\nkind = "overload"\nstart = "soon"\nduration = 2\n',
        "faults[0].start: expected a number, got 'soon'",
    ),
    "unknown_fault_key": (
        '[[faults]]\nkind = "power_drain"\nstart = 1\nduration = 2\nstrength = 3\n',
        "faults[0].strength: unknown key; expected one of: kind, name, start",
    ),
    "unknown_parameter": (
        '[[faults]]\nkind = "power_drain"\nstart = 1\nduration = 2\n'
        "[faults.parameters]\nresistance_ohm = 5\nohms = 3\n",
        "faults[0].parameters.ohms: unknown parameter of 'power_drain'",
    ),
    "missing_start": (
        '[[faults]]\nkind = "power_drain"\nduration = 2\n',
        "faults[0].start: missing",
    ),
    "duplicate_name": (
        '[[faults]]\nkind = "encoder_dropout"\ntarget = "fl"\nstart = 1\nduration = 2\n'
        '[[faults]]\nkind = "encoder_dropout"\ntarget = "fr"\nstart = 5\nduration = 2\n',
        "faults[1].name: duplicate fault name 'encoder_dropout'",
    ),
    "unknown_top_key": ("", "colour: unknown key; expected one of"),
    "unknown_mission_field": ("", "mission.speed: unknown mission field"),
    "bad_mission_value": ("", "mission.duration_s: expected"),
    "bad_toml": ("[[faults]\n", "invalid TOML"),
}


def _write_invalid(tmp_path: Path, case: str) -> Path:
    body, _ = INVALID[case]
    base = BASE
    if case == "unknown_mission_field":
        base += "speed = 3\n"
    if case == "unknown_top_key":
        base = "colour = 'red'\n" + base
    if case == "bad_mission_value":
        base = "[mission]\nduration_s = -1\n"
    p = tmp_path / f"{case}.toml"
    p.write_text(textwrap.dedent(base) + body)
    return p


@pytest.mark.parametrize("case", sorted(INVALID))
def test_invalid_files_name_file_field_and_expectation(tmp_path, case, capsys):
    p = _write_invalid(tmp_path, case)
    with pytest.raises(ValueError) as err:
        load_scenario(p)
    msg = str(err.value)
    assert msg.startswith(f"{p}: "), msg
    assert INVALID[case][1] in msg, msg
    assert "\n" not in msg
    # The command line gives the same message on one line and a non-zero exit.
    with pytest.raises(SystemExit) as code:
        main(["scenarios", "validate", str(p)])
    assert code.value.code != 0
    err_text = capsys.readouterr().err
    assert err_text.startswith("faultbed: error: ") and err_text.count("\n") == 1
    assert INVALID[case][1] in err_text


def test_multi_mission_errors_name_the_mission(tmp_path):
    p = tmp_path / "m.toml"
    p.write_text(
        '[[missions]]\nname = "one"\n[[missions]]\nname = "two"\n'
        '[[missions.faults]]\nkind = "overload"\nstart = 1\nduration = 2\n'
        "[missions.faults.parameters]\nmass_kg = -1\n"
    )
    with pytest.raises(ValueError, match=r"m.toml: missions\[1\].faults\[0\].parameters.mass_kg"):
        load_scenario(p)
    p.write_text('[[faults]]\nkind = "x"\nstart = 1\nduration = 1\n[[missions]]\nname = "a"\n')
    with pytest.raises(ValueError, match="top-level"):
        load_scenario(p)
    p.write_text('[[missions]]\nname = "a b"\n')
    with pytest.raises(ValueError, match=r"missions\[0\].name: expected a name"):
        load_scenario(p)


def test_cli_list_show_validate_kinds(capsys):
    main(["scenarios", "list"])
    out = capsys.readouterr().out
    for name in list_scenarios():
        assert name in out
    main(["scenarios", "show", "paper_test_set"])
    out = capsys.readouterr().out
    assert "overload-b" in out and "100..160 s" in out and "mass_kg=25.0" in out
    main(["scenarios", "show", "power_drain", "--source"])
    assert capsys.readouterr().out == (LIBRARY / "power_drain.toml").read_text()
    main(["scenarios", "validate", str(LIBRARY / "lifelong.toml")])
    assert "ok (1 mission(s), 8 fault(s))" in capsys.readouterr().err
    main(["scenarios", "kinds"])
    out = capsys.readouterr().out
    assert all(k in out for k in fault_kinds()) and "resistance_ohm [ohm]" in out
    with pytest.raises(SystemExit) as code:
        main(["scenarios", "show", "nope"])
    assert code.value.code == 2
    assert "unknown scenario 'nope'" in capsys.readouterr().err


INTERMITTENT = """
[mission]
duration_s = 120
[[faults]]
kind = "tyre_grip_loss"
target = "rl"
start = 80.0
duration = 30.0
profile = "intermittent"
period_s = 5.0
duty = 0.4
[faults.parameters]
friction_scale = 0.3
[[faults]]
kind = "overload"
start = 10.0
duration = 30.0
profile = "ramp"
ramp_s = 10.0
[faults.parameters]
mass_kg = 30.0
"""


def test_with_duration_rescales_the_intermittent_period(tmp_path):
    path = tmp_path / "grip.toml"
    path.write_text(INTERMITTENT)
    s = load_scenario(path).with_duration(40.0)
    grip, load = s.faults
    # 5 s x 40 / 120 = 1.666... s, on the 20 ms grid; duty kept.
    assert grip.profile.period_s == pytest.approx(1.66) and grip.profile.duty == 0.4
    assert load.profile.ramp_s == pytest.approx(3.34)
    # Shortened hard, every fault keeps a labelled sample (a ramp two in its window).
    tiny = load_scenario(path).with_duration(0.2)
    grip, load = tiny.faults
    assert grip.profile.duty * grip.profile.period_s >= 0.02 - 1e-9
    assert load.duration >= 0.04 - 1e-9
    for f in tiny.faults:
        assert any(f.intensity(k / 50.0) > 0 for k in range(tiny.mission.n_samples))


def test_with_duration_too_short_for_a_ramp_is_refused(tmp_path):
    path = tmp_path / "grip.toml"
    path.write_text(INTERMITTENT)
    with pytest.raises(ValueError, match=r"duration: 0\.02 s is too short .*no labelled"):
        load_scenario(path).with_duration(0.02)
    with pytest.raises(ValueError, match="86400"):
        load_scenario(path).with_duration(1e9)
