"""`faultbed teacher fit` and `faultbed teacher score` end to end on small recordings."""

from __future__ import annotations

import json
import os
import stat

import numpy as np
import pyarrow.parquet as pq
import pytest
from faultbed.detector.cli import main
from faultbed.scenarios.recording import Recording, time_base

CHANNELS = ["wheel.fl.speed", "wheel.fl.current", "battery.voltage", "imu.gyro.z"]


def make_recording(path, n=1500, seed=0, channels=CHANNELS, fault=False):
    rng = np.random.default_rng(seed)
    t = time_base(n)
    base = np.stack([np.sin(t * (1 + i) + seed) for i in range(len(channels))], axis=1)
    data = base * np.arange(1, len(channels) + 1) + 0.05 * rng.normal(size=(n, len(channels)))
    label = np.zeros(n, dtype=np.int8)
    if fault:
        data[800:900, 1] += 5 * rng.normal(size=100)
        label[800:900] = 1
    names = ["f" if v else "" for v in label]
    Recording(t, data, channels, label, names, {"seed": seed}).write(path)
    return path


def run(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    out = capsys.readouterr()
    return exc.value.code, out.out, out.err


def ok(argv, capsys):
    try:
        main(argv)
    except SystemExit as exc:  # click may exit 0 explicitly
        assert exc.code in (0, None), capsys.readouterr().err
    return capsys.readouterr()


@pytest.fixture
def recs(tmp_path):
    d = tmp_path / "nominal"
    d.mkdir()
    for s in range(3):
        make_recording(d / f"nom_seed{s}.parquet", seed=s)
    return d


def test_fit_then_score_beside_and_into_out(recs, tmp_path, capsys):
    teacher = tmp_path / "teacher"
    out = ok(["teacher", "fit", "--recordings", str(recs), "--out", str(teacher),
              "--teacher", "pca", "--seed", "1", "--quiet"], capsys)  # fmt: skip
    assert "pca Teacher fitted on 3 recordings" in out.out
    assert json.loads((teacher / "faultbed.json").read_text())["channels"] == CHANNELS
    faulty = make_recording(tmp_path / "faulty_seed9.parquet", seed=9, fault=True)
    ok(["teacher", "score", "--teacher", str(teacher), str(faulty), "-q"], capsys)
    table = pq.read_table(tmp_path / "faulty_seed9.scores.parquet")
    assert table.column_names == ["t", "score"]
    score = table.column("score").to_numpy()
    assert score.shape == (1500,) and np.isfinite(score).all()
    assert np.array_equal(table.column("t").to_numpy(), time_base(1500))
    assert score[800:900].mean() > 3 * np.median(score[:700])
    meta = json.loads(table.schema.metadata[b"faultbed"])
    assert meta["teacher"] == "pca" and meta["recording"] == "faulty_seed9.parquet"
    # A folder of recordings, scores into --out; score files are never taken as input.
    ok(["teacher", "score", "--teacher", str(teacher), str(recs), "--out", str(tmp_path / "s")],
       capsys)  # fmt: skip
    ok(["teacher", "score", "--teacher", str(teacher), str(recs), "-q"], capsys)
    ok(["teacher", "score", "--teacher", str(teacher), str(recs), "-q"], capsys)
    assert sorted(p.name for p in (tmp_path / "s").iterdir()) == [
        f"nom_seed{s}.scores.parquet" for s in range(3)
    ]
    assert len(list(recs.glob("*.scores.parquet"))) == 3


def test_score_files_follow_the_umask(recs, tmp_path, capsys):
    teacher = tmp_path / "teacher"
    ok(["teacher", "fit", "--recordings", str(recs), "--out", str(teacher), "--teacher", "pca",
        "-q"], capsys)  # fmt: skip
    old = os.umask(0o022)
    try:
        ok(["teacher", "score", "--teacher", str(teacher), str(recs), "--out",
            str(tmp_path / "s"), "-q"], capsys)  # fmt: skip
    finally:
        os.umask(old)
    for p in (tmp_path / "s").iterdir():
        assert stat.S_IMODE(p.stat().st_mode) == 0o644, p


def test_tspulse_fit_with_a_short_budget(recs, tmp_path, capsys):
    teacher = tmp_path / "ts"
    out = ok(["teacher", "fit", "--recordings", str(recs), "--out", str(teacher),
              "--time-budget", "3", "-q"], capsys)  # fmt: skip
    assert "tspulse Teacher fitted" in out.out
    assert (teacher / "model.safetensors").is_file() and (teacher / "config.json").is_file()
    ok(["teacher", "score", "--teacher", str(teacher), str(recs / "nom_seed0.parquet"), "-q"],
       capsys)  # fmt: skip
    score = pq.read_table(recs / "nom_seed0.scores.parquet").column("score").to_numpy()
    assert np.isfinite(score).all() and score.shape == (1500,)


def test_errors_are_one_line(recs, tmp_path, capsys):
    teacher = tmp_path / "teacher"
    ok(["teacher", "fit", "--recordings", str(recs), "--out", str(teacher), "--teacher", "pca",
        "-q"], capsys)  # fmt: skip
    cases = []
    # Channel-set mismatch between recordings.
    other = tmp_path / "other"
    other.mkdir()
    make_recording(other / "a.parquet", channels=CHANNELS)
    make_recording(other / "b.parquet", channels=[*CHANNELS[:3], "imu.gyro.x"])
    cases.append((["teacher", "fit", "--recordings", str(other), "--out", str(tmp_path / "x"),
                   "--teacher", "pca"], "'imu.gyro."))  # fmt: skip
    # A recording lacking a channel the Teacher needs.
    cases.append((["teacher", "score", "--teacher", str(teacher), str(other / "b.parquet")],
                  "has no channel 'imu.gyro.z'"))  # fmt: skip
    # Shorter than the window.
    short = make_recording(tmp_path / "short.parquet", n=10)
    cases.append((["teacher", "score", "--teacher", str(teacher), str(short)], "shorter than"))
    # Missing inputs, foreign directories.
    cases.append((["teacher", "score", "--teacher", str(tmp_path / "nope"), str(short)],
                  "no such Teacher directory"))  # fmt: skip
    cases.append((["teacher", "score", "--teacher", str(recs), str(short)],
                  "not a faultbed Teacher directory"))  # fmt: skip
    cases.append((["teacher", "fit", "--recordings", str(tmp_path / "nope"), "--out",
                   str(tmp_path / "y")], "no such file or folder"))  # fmt: skip
    cases.append((["teacher", "fit", "--recordings", str(recs), "--out", str(tmp_path / "z"),
                   "--weights", str(tmp_path / "nope")], "no such weights directory"))  # fmt: skip
    cases.append((["teacher", "fit", "--recordings", str(recs), "--out", str(tmp_path / "z"),
                   "--teacher", "pca", "--time-budget", "-1"], "--time-budget"))  # fmt: skip
    for bad in ("nan", "inf", "0"):  # nan never ends the training loop
        cases.append((["teacher", "fit", "--recordings", str(recs), "--out",
                       str(tmp_path / "z"), "--time-budget", bad],
                      "--time-budget: expected a finite number of seconds > 0"))  # fmt: skip
    for argv, needle in cases:
        code, _, err = run([*argv, "-q"], capsys)
        assert code == 2, (argv, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("faultbed: error:"), err
        assert needle in lines[0], (needle, lines[0])
    # A refused fit leaves nothing behind.
    assert not (tmp_path / "x").exists()


def test_help(capsys):
    for verb in (
        ["teacher", "--help"],
        ["teacher", "fit", "--help"],
        ["teacher", "score", "--help"],
    ):
        out = ok(verb, capsys)
        assert "Usage" in out.out


def test_a_registered_teacher_kind_is_usable_by_the_verbs_and_the_run_config(
    recs, tmp_path, capsys, monkeypatch
):
    import faultbed.detector.cli.teacher as verb  # imported before the kind is registered
    from faultbed.detector.pipeline.config import parse_config
    from faultbed.models.teacher import load_teacher, registry

    from tests.models.test_teacher_registry import register_doc_example

    fit = ["teacher", "fit", "--recordings", str(recs), "--teacher", "zscore"]
    raw = {"teacher": {"kinds": ["zscore", "pca"], "zscore": {"floor": 0.01}}}
    with pytest.raises(ValueError, match=r"\[teacher\] unknown key 'zscore'"):
        parse_config(raw)
    code, _, err = run([*fit, "--out", str(tmp_path / "no")], capsys)
    assert code == 2 and "'zscore' is not one of" in err and "Traceback" not in err
    monkeypatch.setattr(registry.TEACHERS, "entries", dict(registry.TEACHERS.entries))
    register_doc_example()
    choice = next(p for p in verb.fit_command.params if p.name == "kind").type
    assert "zscore" in choice.choices
    with pytest.raises(ValueError, match=r"kinds: expected one of tspulse, .*zscore, got 'nope'"):
        parse_config({"teacher": {"kinds": ["nope"]}})
    cfg = parse_config(raw)
    assert cfg.teachers == ("zscore", "pca")
    assert cfg.teacher_options("zscore") == {"floor": 0.01}
    teacher = tmp_path / "zscore"
    out = ok([*fit, "--out", str(teacher), "--quiet"], capsys)
    assert "zscore Teacher fitted on 3 recordings" in out.out
    assert json.loads((teacher / "faultbed.json").read_text())["kind"] == "zscore"
    faulty = make_recording(tmp_path / "faulty_seed9.parquet", seed=9, fault=True)
    ok(["teacher", "score", "--teacher", str(teacher), str(faulty), "-q"], capsys)
    score = pq.read_table(tmp_path / "faulty_seed9.scores.parquet").column("score").to_numpy()
    # What the library gives for the same recording, through load_teacher.
    rec = Recording.read(faulty)
    assert np.array_equal(score, load_teacher(teacher).score(rec.data))
    assert score[800:900].mean() > score[:700].mean()  # the noisy fault raises it
    # --weights belongs to the tspulse Teachers, not to a new kind.
    code, _, err = run([*fit, "--out", str(tmp_path / "w"), "--weights", "x"], capsys)
    assert code == 2 and "not zscore" in err
