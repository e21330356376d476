"""Fuzz the scenario parser and ``faultbed scenarios validate``.

Generated and mutated TOML texts must end in a validated scenario or a one-line
ValueError naming the file (CLI: exit 0, or exit 2 with one line on stderr): never
another exception, a traceback, a hang, or a change to the file. The concrete bad
files of the input audit are kept below as a regular corpus.
"""

from __future__ import annotations

import contextlib
import io
import math
import tempfile
from pathlib import Path

import pytest
from faultbed.detector.cli import main
from faultbed.scenarios.schema import LIBRARY, MAX_DEPTH, load_scenario
from hypothesis import given
from hypothesis import strategies as st

from tests.fuzz.conftest import FUZZ, HEAVY

LIBRARY_TEXTS = [p.read_text(encoding="utf-8") for p in sorted(LIBRARY.glob("*.toml"))]
MISSION_KEYS = [
    "duration_s",
    "waypoints",
    "route_legs",
    "route_leg_m",
    "terrain_size_m",
    "terrain_bumps",
    "terrain_friction_patches",
    "terrain_friction",
    "pedestrian_rate_per_min",
    "payload_kg",
    "battery_soc",
    "cruise_speed",
]
FAULT_KEYS = ["kind", "name", "start", "duration", "profile", "ramp_s", "period_s", "duty"]


def run_cli(args: list[str]) -> tuple[int, str, str]:
    """``faultbed ARGS`` in this process, as the console script runs it."""
    out, err = io.StringIO(), io.StringIO()
    code = 0
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            main(args)
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 1
    return code, out.getvalue(), err.getvalue()


def check_file(path: Path) -> None:
    """The library and the CLI agree: ok, or one line naming the file; file untouched."""
    before = path.read_bytes()
    try:
        scenario = load_scenario(path)
    except (ValueError, OSError) as exc:
        message = str(exc)
        assert "\n" not in message, message
        assert message.startswith(str(path)), message
        ok = False
    else:
        ok = True
        # A validated scenario is one that generate can run: finite, bounded sizes.
        for m in scenario:
            assert math.isfinite(m.spec.duration_s) and m.spec.n_samples >= 1
            for f in m.faults:
                assert 0 <= f.start < f.end <= m.spec.duration_s + 1e-9
    code, _, err = run_cli(["scenarios", "validate", str(path)])
    assert "Traceback" not in err
    if ok:
        assert code == 0 and "ok (" in err, err
    else:
        assert code == 2, (code, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("faultbed: error: "), err
    assert path.read_bytes() == before


# -- TOML values, including the hostile ones ----------------------------------------------
def toml_float(x: float) -> str:
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return repr(x)


scalars = st.one_of(
    st.integers(min_value=-(2**63), max_value=2**63 - 1).map(str),
    st.integers(min_value=2**63, max_value=10**500).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(toml_float),
    st.sampled_from(["1e9", "1e-12", "0", "-1", "1e308", "true", "false", '""', '"fl"']),
    st.text(max_size=20).map(
        lambda s: '"' + s.encode("unicode_escape").decode().replace('"', "") + '"'
    ),
)


def nested(depth: int) -> st.SearchStrategy[str]:
    """An inline array or table nested ``depth`` deep (beyond MAX_DEPTH as well)."""
    return st.sampled_from(["[", "{a = "]).map(
        lambda o: o * depth + "1" + ("]" if o == "[" else "}") * depth
    )


values = st.recursive(
    scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4).map(lambda xs: "[" + ", ".join(xs) + "]"),
        st.dictionaries(st.sampled_from(["a", "b", "c"]), inner, max_size=3).map(
            lambda d: "{" + ", ".join(f"{k} = {v}" for k, v in d.items()) + "}"
        ),
    ),
    max_leaves=12,
) | st.integers(min_value=MAX_DEPTH - 2, max_value=600).flatmap(nested)


@st.composite
def scenario_texts(draw: st.DrawFn) -> str:
    lines = []
    if draw(st.booleans()):
        lines.append(f"description = {draw(values)}")
    if draw(st.booleans()):
        lines.append("[mission]")
        for key in draw(st.lists(st.sampled_from(MISSION_KEYS), max_size=4, unique=True)):
            lines.append(f"{key} = {draw(values)}")
    for _ in range(draw(st.integers(0, 3))):
        lines.append("[[faults]]")
        lines.append(f'kind = "{draw(st.sampled_from(["overload", "power_drain", "nope"]))}"')
        for key in draw(st.lists(st.sampled_from(FAULT_KEYS[1:]), max_size=5, unique=True)):
            lines.append(f"{key} = {draw(values)}")
        if draw(st.booleans()):
            lines.append("[faults.parameters]")
            lines.append(f"mass_kg = {draw(values)}")
    return "\n".join(lines) + "\n"


@st.composite
def mutated_library(draw: st.DrawFn) -> bytes:
    data = bytearray(draw(st.sampled_from(LIBRARY_TEXTS)).encode())
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["cut", "flip", "insert", "dup", "number"]))
        i = draw(st.integers(0, max(len(data) - 1, 0)))
        if op == "cut":
            del data[i : i + draw(st.integers(1, 200))]
        elif op == "flip" and data:
            data[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "insert":
            data[i:i] = draw(st.binary(min_size=1, max_size=20))
        elif op == "dup":
            data[i:i] = data[i : i + draw(st.integers(1, 300))]
        else:
            data[i:i] = draw(
                st.sampled_from(["nan", "inf", "1e9", "-1", "1e-12", "9" * 30])
            ).encode()
    return bytes(data)


def check_text(text: str) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "fuzz.toml"
        path.write_text(text, encoding="utf-8")
        check_file(path)


def check_bytes(data: bytes) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "mutant.toml"
        path.write_bytes(data)
        check_file(path)


@pytest.mark.timeout(300)
@FUZZ
@given(text=scenario_texts())
def test_generated_scenarios_validate_or_fail_in_one_line(text: str) -> None:
    check_text(text)


@pytest.mark.timeout(300)
@FUZZ
@given(data=mutated_library())
def test_mutated_library_scenarios_validate_or_fail_in_one_line(data: bytes) -> None:
    check_bytes(data)


@pytest.mark.slow
@pytest.mark.timeout(3600)
@HEAVY
@given(text=scenario_texts(), data=mutated_library())
def test_heavy_fuzz_of_both_properties(text: str, data: bytes) -> None:
    """Many more examples, not derandomised (``pytest -m slow``)."""
    check_text(text)
    check_bytes(data)


# -- the concrete bad files of the audit, as a regular corpus ------------------------------
FAULT = (
    '[[faults]]\nkind = "overload"\nstart = {start}\nduration = {duration}\n{extra}\n'
    "[faults.parameters]\nmass_kg = 20\n"
)


def fault(start: str = "10", duration: str = "5", extra: str = "") -> str:
    return "[mission]\nduration_s = 30\n" + FAULT.format(
        start=start, duration=duration, extra=extra
    )


CORPUS = {
    "empty": ("", "empty scenario"),
    "only_comments": ("# a comment\n\n# another\n", "empty scenario"),
    "only_description": ('description = "nothing else"\n', "empty scenario"),
    "nan_waypoint": (
        "[mission]\nwaypoints = [[nan, 1.0]]\n",
        "mission.waypoints[0][0]: expected a finite",
    ),
    "inf_duration": ("[mission]\nduration_s = inf\n", "mission.duration_s: expected a finite"),
    "nan_parameter": (
        fault().replace("mass_kg = 20", "mass_kg = nan"),
        "faults[0].parameters.mass_kg",
    ),
    "route_legs_1e9": ("[mission]\nroute_legs = 1000000000\n", "[1, 10000]"),
    "bumps_1e9": ("[mission]\nterrain_bumps = 1000000000\n", "[0, 10000]"),
    "patches_1e9": ("[mission]\nterrain_friction_patches = 1000000000\n", "[0, 500]"),
    "pedestrians_1e9": ("[mission]\npedestrian_rate_per_min = 1e9\n", "pedestrian_rate_per_min"),
    "duration_1e9": ("[mission]\nduration_s = 1e9\n", "mission.duration_s"),
    "waypoints_too_many": (
        "[mission]\nwaypoints = [" + ", ".join(["[1, 1]"] * 10001) + "]\n",
        "1 to 10000",
    ),
    "faults_too_many": (
        "[mission]\nduration_s = 30\n"
        + "".join(
            FAULT.format(start="1", duration="1", extra=f'name = "f{i}"') for i in range(101)
        ),
        "at most 100",
    ),
    "deep_inline_arrays": ("a = " + "[" * 2000 + "]" * 2000 + "\n", "nested deeper"),
    "deep_inline_tables": ("a = " + "{b = " * 300 + "1" + "}" * 300 + "\n", "nested deeper"),
    "deep_parameters": (
        fault().replace("mass_kg = 20", "mass_kg = " + "[" * 50 + "]" * 50),
        "nested deeper",
    ),
    "fault_1e-12_s": (fault(duration="1e-12"), "holds no labelled 20 ms sample"),
    "fault_between_samples": (fault(start="10.005", duration="0.01"), "holds no labelled"),
    "ramp_one_sample": (
        fault(duration="0.02", extra='profile = "ramp"\nramp_s = 1'),
        "two for a ramp",
    ),
    "intermittent_sub_sample_on_phase": (
        fault(extra='profile = "intermittent"\nperiod_s = 1\nduty = 0.001'),
        "shorter than one 20 ms sample",
    ),
    "long_description": ('description = "' + "x" * 3000 + '"\n[mission]\n', "at most 2000"),
    "binary": ("\x00\x01\x02", "invalid TOML"),
    "huge_integer_duration": ("[mission]\nduration_s = 1" + "0" * 400 + "\n", "64-bit integer"),
    "huge_integer_parameter": (
        fault().replace("mass_kg = 20", "mass_kg = 1" + "0" * 30),
        "faults[0].parameters.mass_kg: expected a 64-bit integer",
    ),
}


@pytest.mark.parametrize("name", sorted(CORPUS))
def test_corpus_of_bad_scenarios_is_refused_in_one_line(name: str, tmp_path: Path) -> None:
    text, needle = CORPUS[name]
    path = tmp_path / f"{name}.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ValueError) as info:
        load_scenario(path)
    assert str(info.value).startswith(str(path)) and needle in str(info.value)
    code, _, err = run_cli(["scenarios", "validate", str(path)])
    assert code == 2 and len(err.strip().splitlines()) == 1 and needle in err, err


def test_oversized_file_is_refused_before_parsing(tmp_path: Path) -> None:
    path = tmp_path / "big.toml"
    path.write_text("[mission]\n" + "# padding\n" * 120_000)
    with pytest.raises(ValueError, match="larger than 1048576 bytes"):
        load_scenario(path)


@pytest.mark.parametrize("name", ["sub_sample_fault", "between_samples"])
def test_generate_refuses_what_validate_refuses(name: str, tmp_path: Path) -> None:
    text = fault(duration="1e-12") if name == "sub_sample_fault" else fault("10.005", "0.01")
    path = tmp_path / "bad.toml"
    path.write_text(text)
    out = tmp_path / "out"
    code, _, err = run_cli(["generate", "--scenario", str(path), "--seed", "0", "--out", str(out)])
    assert code == 2 and "holds no labelled" in err and len(err.strip().splitlines()) == 1
    assert not any(out.glob("*.parquet")) if out.exists() else True
