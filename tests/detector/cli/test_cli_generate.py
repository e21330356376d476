"""``faultbed generate``: naming, seeds, twins, parallel jobs, overwrite guard, bad input."""

from __future__ import annotations

import os
import stat

import numpy as np
import pytest
from faultbed.detector.pipeline.generate import plan
from faultbed.scenarios import Recording, load_scenario
from faultbed.scenarios.schema import list_scenarios

from tests.cli_helpers import run_cli


def run(argv, capsys):
    """Run the CLI; return (exit code, stdout, stderr)."""
    return run_cli(capsys, *argv)


@pytest.mark.exact
def test_single_mission_with_twin(tmp_path, capsys):
    out = tmp_path / "rec"
    code, stdout, _ = run(
        [
            "generate",
            "--scenario",
            "power_drain",
            "--seed",
            "2",
            "--duration",
            "6",
            "--twin",
            "--out",
            str(out),
        ],
        capsys,
    )
    assert code == 0
    files = sorted(p.name for p in out.iterdir() if p.suffix == ".parquet")
    assert files == ["power_drain_seed2.parquet", "power_drain_seed2_twin.parquet"]
    assert sorted(p.name for p in out.iterdir() if p.suffix == ".json") == [
        "power_drain_seed2.truth.json"  # the ground truth the twin gives
    ]
    assert stdout.split() == [str(out / f) for f in files]
    rec = Recording.read(out / files[0])
    twin = Recording.read(out / files[1])
    assert rec.n_samples == 300 and rec.meta["seed"] == 2
    assert rec.meta["scenario"]["duration_override"] == 6.0
    (w,) = rec.fault_windows
    assert (w["start"], w["end"]) == (2.0, 4.0)  # 60..120 of 180 s, rescaled to 6 s
    assert rec.label.sum() == 100 and not twin.label.any()
    assert twin.meta["scenario"]["twin"] is True
    k0 = 100
    assert rec.data[:k0].tobytes() == twin.data[:k0].tobytes()
    assert not np.array_equal(
        rec.channel("battery.current")[k0:], twin.channel("battery.current")[k0:]
    )
    # The same as the Python API.
    api = load_scenario("power_drain").with_duration(6).simulate(2)
    assert api.data.tobytes() == rec.data.tobytes()


@pytest.mark.exact
def test_multi_mission_count_and_parallel_jobs_match_serial(tmp_path, capsys):
    serial, parallel = tmp_path / "serial", tmp_path / "parallel"
    args = [
        "generate",
        "-s",
        "paper_test_set",
        "--seed",
        "5",
        "--count",
        "2",
        "--duration",
        "3",
        "--quiet",
    ]
    assert run([*args, "--out", str(serial)], capsys)[0] == 0
    code, stdout, stderr = run([*args, "--jobs", "2", "--out", str(parallel)], capsys)
    assert code == 0 and stderr == ""
    names = sorted(p.name for p in parallel.iterdir())
    missions = [m.name for m in load_scenario("paper_test_set")]
    assert names == sorted(f"paper_test_set_{m}_seed{s}.parquet" for m in missions for s in (5, 6))
    assert len(stdout.split()) == 12
    for name in names:
        a, b = Recording.read(serial / name), Recording.read(parallel / name)
        assert a.data.tobytes() == b.data.tobytes() and a.meta == b.meta
    seeds = {Recording.read(parallel / n).meta["seed"] for n in names}
    assert len(seeds) == 12  # every mission of every seed its own stream


@pytest.mark.exact
def test_refuses_to_overwrite_without_flag(tmp_path, capsys):
    args = [
        "generate",
        "-s",
        "nominal",
        "--seed",
        "0",
        "--duration",
        "2",
        "-q",
        "--out",
        str(tmp_path),
    ]
    assert run(args, capsys)[0] == 0
    target = tmp_path / "nominal_seed0.parquet"
    before = target.read_bytes()
    target.write_bytes(b"precious")  # stands for a file someone wants to keep
    code, _, err = run(args, capsys)
    assert code == 2 and err.count("\n") == 1
    assert "nominal_seed0.parquet: already exists; pass --overwrite" in err
    assert target.read_bytes() == b"precious"
    assert run([*args, "--overwrite"], capsys)[0] == 0
    assert target.read_bytes() == before  # the same seed writes the same file again


def test_plan_names_and_seeds(tmp_path):
    tasks = plan("paper_test_set", tmp_path, seed=10, count=3, twin=True)
    assert len(tasks) == 3 * 6 * 2
    assert tasks[0].path.name == "paper_test_set_power_drain-a_seed10.parquet"
    assert tasks[1].path.name == "paper_test_set_power_drain-a_seed10_twin.parquet"
    assert len({t.path for t in tasks}) == len(tasks)
    # Missions without faults have no twin file: they are their own twin.
    assert len(plan("nominal", tmp_path, seed=0, twin=True)) == 1


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["-s", "no_such", "--seed", "0"], "unknown scenario 'no_such'; built-in scenarios: "),
        (["-s", "nominal", "--seed", "-1"], "--seed: expected an integer >= 0, got '-1'"),
        (["-s", "nominal", "--seed", "one"], "--seed: expected an integer >= 0, got 'one'"),
        (
            ["-s", "nominal", "--seed", "0", "--duration", "-5"],
            "--duration: expected a number of seconds >= 0.02, got '-5'",
        ),
        (["-s", "nominal", "--seed", "0", "--duration", "long"], "--duration: expected"),
        (["-s", "nominal", "--seed", "0", "--duration", "inf"], "--duration: expected"),
        (["-s", "nominal", "--seed", "0", "--duration", "1e9"], "mission.duration_s: expected"),
        (["-s", "nominal", "--seed", "0", "--count", "0"], "--count: expected an integer in [1, "),
        (
            ["-s", "nominal", "--seed", "0", "--count", "1000000000"],
            "--count: expected an integer in [1, 100,000], got '1000000000'",
        ),
        (["-s", "nominal", "--seed", "0", "--jobs", "0"], "--jobs: expected an integer >= 1"),
        (["-s", "missing/file.toml", "--seed", "0"], "missing/file.toml: no such scenario file"),
    ],
)
def test_bad_input_one_line_nonzero_nothing_written(tmp_path, capsys, extra, message):
    out = tmp_path / "out"
    code, _, err = run(["generate", *extra, "--out", str(out)], capsys)
    assert code == 2
    assert err.startswith("faultbed: error: ") and err.count("\n") == 1, err
    assert message in err
    assert not out.exists() or not any(out.iterdir())
    if "unknown scenario" in message:
        assert all(name in err for name in list_scenarios())


def test_an_empty_out_is_refused_not_the_current_directory(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, _, err = run(["generate", "-s", "nominal", "--seed", "0", "--out", ""], capsys)
    assert code == 2 and err.count("\n") == 1
    assert "--out: expected a folder, got an empty name" in err
    assert list(tmp_path.iterdir()) == []


def test_recordings_follow_the_umask(tmp_path, capsys):
    old = os.umask(0o022)
    try:
        args = ["generate", "-s", "nominal", "--seed", "0", "--duration", "1", "-q"]
        assert run([*args, "--out", str(tmp_path / "a")], capsys)[0] == 0
        os.umask(0o077)
        assert run([*args, "--out", str(tmp_path / "b")], capsys)[0] == 0
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "a" / "nominal_seed0.parquet").stat().st_mode) == 0o644
    assert stat.S_IMODE((tmp_path / "b" / "nominal_seed0.parquet").stat().st_mode) == 0o600


def test_unwritable_directory_and_invalid_file(tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    code, _, err = run(
        [
            "generate",
            "-s",
            "nominal",
            "--seed",
            "0",
            "--duration",
            "1",
            "--out",
            str(blocker / "sub"),
        ],
        capsys,
    )
    assert code == 2 and err.count("\n") == 1 and "cannot write there" in err
    bad = tmp_path / "bad.toml"
    bad.write_text('[[faults]]\nkind = "overload"\nstart = 1\nduration = 2\n')
    code, _, err = run(
        ["generate", "-s", str(bad), "--seed", "0", "--out", str(tmp_path / "o")], capsys
    )
    assert code == 2 and f"{bad}: faults[0].parameters.mass_kg: missing" in err


def test_help(capsys):
    code, stdout, _ = run(["generate", "--help"], capsys)
    assert code == 0 and "--twin" in stdout and "--jobs" in stdout
