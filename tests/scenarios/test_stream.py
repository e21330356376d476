"""Streams: a [stream] table expands into consecutive missions with drift and placed
faults; the library's lifelong streams hold what the lifelong benchmark needs."""

from __future__ import annotations

import copy
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
from faultbed.detector.pipeline.dataset import load_suite
from faultbed.scenarios.mission import MissionSpec, simulate
from faultbed.scenarios.schema import load_scenario, parse_scenario

DATA = Path(__file__).parents[1] / "data"
PAPER_KINDS = ("power_drain", "overload", "gnss_jamming")


def _doc() -> dict:
    return tomllib.loads((DATA / "lifelong_mini.toml").read_text())


def _parse(doc: dict):
    return parse_scenario(doc, name="mini", source="mini.toml")


def test_a_stream_expands_into_consecutive_missions_with_drift_and_placed_faults():
    s = _parse(_doc())
    assert [m.name for m in s.missions] == [f"m{k:04d}" for k in range(6)]
    assert [m.seed_offset for m in s.missions] == [1000 * k for k in range(6)]
    assert {m.spec.duration_s for m in s.missions} == {72.0}
    # linear drift from the first mission to the last
    r = [m.spec.battery_resistance_scale for m in s.missions]
    assert r == pytest.approx(np.linspace(1.0, 1.5, 6))
    # faults at 0.005 h = 18 s into mission 0, 0.045 h = 18 s into mission 2, ...
    placed = [(k, f.name, f.start) for k, m in enumerate(s.missions) for f in m.faults]
    assert placed == [
        (0, "overload-1", 18.0),
        (2, "overload-2", 18.0),
        (3, "power_drain-1", 18.0),
        (4, "overload-3", 18.0),
    ]
    # the twin drops the faults and keeps every mission's drift
    t = s.twin()
    assert all(not m.faults for m in t.missions)
    assert [m.spec for m in t.missions] == [m.spec for m in s.missions]
    assert s.raw["stream"]["hours"] == 0.12  # the file as written, not its expansion


def test_a_drifting_count_stays_an_integer():
    doc = _doc()
    doc["stream"]["drift"].append({"field": "terrain_bumps", "from": 10, "to": 60})
    bumps = [m.spec.terrain_bumps for m in _parse(doc).missions]
    assert bumps == [10, 20, 30, 40, 50, 60] and all(type(b) is int for b in bumps)
    # a float field written with integers still drifts smoothly
    doc["stream"]["drift"][0].update(**{"from": 1, "to": 2})
    r = [m.spec.battery_resistance_scale for m in _parse(doc).missions]
    assert r == pytest.approx([1.0, 1.2, 1.4, 1.6, 1.8, 2.0])


def test_staged_drift_takes_equal_steps():
    doc = _doc()
    stage = {"field": "payload_kg", "from": [0, 0], "to": [20, 30], "steps": 3}
    doc["stream"]["drift"].append(stage)
    s = _parse(doc)
    assert [m.spec.payload_kg for m in s.missions] == [
        [0.0, 0.0], [0.0, 0.0], [10.0, 15.0], [10.0, 15.0], [20.0, 30.0], [20.0, 30.0],
    ]  # fmt: skip


@pytest.mark.parametrize(
    ("change", "message"),
    [
        # a stream shorter than the occurrences it requests
        (lambda d: d["stream"]["faults"][2].update(at_h=0.119), "ends after the stream's 0.12 h"),
        # recurrences that overlap
        (lambda d: d["stream"]["faults"][1].update(at_h=0.0051), "overlaps stream.faults[0]"),
        # drift parameters outside bounds
        (
            lambda d: d["stream"]["drift"][0].update(to=4.0),
            "stream.drift[0].to.battery_resistance_scale: expected a number in [1.0, 3.0]",
        ),
        (
            lambda d: d["stream"]["drift"][1].update(**{"from": 0.5}),
            "stream.drift[1].from.tyre_radius_scale",
        ),
        (lambda d: d["stream"]["drift"][0].update(field="speed"), "unknown mission field"),
        (lambda d: d["stream"]["drift"][0].update(to=[1, 2]), "must both be numbers or both"),
        (lambda d: d["stream"]["drift"].append(dict(d["stream"]["drift"][0])), "drifts twice"),
        # a fault that crosses a seam, or placed by start
        (lambda d: d["stream"]["faults"][0].update(at_h=0.018), "crosses the seam into mission 1"),
        (lambda d: d["stream"]["faults"][0].update(start=1.0), "starts at at_h"),
        (
            lambda d: d["stream"]["faults"][0]["parameters"].update(mass_kg=-1),
            "stream.faults[0].parameters.mass_kg",
        ),
        (lambda d: d["stream"].update(hours=0.125), "not a whole number of 72 s missions"),
        (lambda d: d["stream"].update(laps=3), "stream.laps: unknown key"),
        (lambda d: d.update(faults=[]), "[[missions]] and top-level [[faults]] are not allowed"),
    ],
)
def test_bad_streams_are_refused_in_one_line_naming_the_key(change, message):
    doc = copy.deepcopy(_doc())
    change(doc)
    with pytest.raises(ValueError) as err:
        _parse(doc)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_wear_is_nominal_physics_the_twin_holds_too():
    base = MissionSpec(duration_s=8.0)
    worn = MissionSpec(duration_s=8.0, battery_resistance_scale=2.5, tyre_radius_scale=0.92)
    a, b = simulate(base, 3), simulate(worn, 3)
    assert not b.label.any()  # a condition, not a fault
    v = b.channels.index("battery.voltage")
    assert np.mean(b.data[50:, v]) < np.mean(a.data[50:, v])  # an aged pack sags more
    tyres = simulate(MissionSpec(duration_s=8.0, tyre_radius_scale=0.92), 3)
    assert not tyres.label.any() and not np.array_equal(tyres.data, a.data)


def _occurrences(s):
    out = []
    for k, m in enumerate(s.missions):
        out += [(k * m.spec.duration_s + f.start, f) for f in m.faults]
    return sorted(out, key=lambda o: o[0])


def test_the_eight_hour_stream_holds_what_the_lifelong_benchmark_needs():
    s = load_scenario("lifelong_8h")
    mission_s = s.missions[0].spec.duration_s
    assert len(s.missions) * mission_s >= 8 * 3600
    occ = _occurrences(s)
    by_kind: dict[str, list] = {}
    for t, f in occ:
        by_kind.setdefault(f.kind, []).append((t, f))
    for kind in PAPER_KINDS:  # every test kind recurs, hours apart, changed each time
        ts = [t for t, _ in by_kind[kind]]
        assert len(ts) >= 3 and min(np.diff(ts)) >= 0.7 * 3600
        looks = {json.dumps(f.window()["parameters"], sort_keys=True) for _, f in by_kind[kind]}
        assert len(looks) == len(ts)
    late = [k for k, v in by_kind.items() if v[0][0] > 4 * 3600]
    assert len(late) >= 2  # late novelties
    assert any(len(m.faults) > 1 and m.faults[1].start < m.faults[0].end for m in s.missions)
    drift = {d["field"] for d in s.raw["stream"]["drift"]}
    assert {"battery_resistance_scale", "battery_soc", "tyre_radius_scale", "payload_kg",
            "terrain_base_friction"} <= drift  # fmt: skip
    first, last = s.missions[0].spec, s.missions[-1].spec
    assert last.battery_resistance_scale > first.battery_resistance_scale
    assert last.tyre_radius_scale < first.tyre_radius_scale


def test_the_one_hour_stream_repeats_the_test_kinds_and_has_a_late_novelty():
    s = load_scenario("lifelong_1h")
    occ = _occurrences(s)
    kinds = [f.kind for _, f in occ]
    assert all(kinds.count(k) == 3 for k in PAPER_KINDS)
    assert [k for k in kinds if k not in PAPER_KINDS] and occ[-1][0] > 0.75 * 3600


def test_the_lifelong_suite_keeps_its_streams_in_their_own_split(tmp_path):
    suite = load_suite("lifelong")
    seeds = suite.simulator_seeds()
    assert len(seeds["test"]) == 2 * 160
    text = (Path(suite.path).read_text()).replace("seeds = [300, 301]", "seeds = [1500]")
    bad = tmp_path / "lifelong.toml"
    bad.write_text(text)
    with pytest.raises(ValueError, match="share simulator seed 1500"):
        load_suite(bad)


def test_scenarios_show_lists_a_streams_drift_and_its_placed_faults(capsys):
    from faultbed.detector.cli import main

    main(["scenarios", "show", "lifelong_1h"])
    out = capsys.readouterr().out
    assert "stream: 1 h, 20 missions" in out
    assert "drift payload_kg: [0.0, 10.0] -> [10.0, 25.0] in 4 stages" in out
    assert "overload-2 (overload): 72..142 s, ramp" in out  # 0.47 h is mission 9, 72 s in
