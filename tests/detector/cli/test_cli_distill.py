"""`faultbed distill` end to end on small recordings and a PCA Teacher."""

from __future__ import annotations

import numpy as np
import pytest
from faultbed.models.student import Student
from faultbed.models.teacher import make_teacher
from faultbed.scenarios.recording import Recording, time_base

from tests.cli_helpers import run_cli

CHANNELS = ("wheel.fl.speed", "wheel.fl.current", "battery.voltage", "imu.gyro.z")


def _data(n: int, seed: int, channels=CHANNELS) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = time_base(n)
    base = np.stack([np.sin(t * (1 + i) + seed) for i in range(len(channels))], axis=1)
    return base * np.arange(1, len(channels) + 1) + 0.05 * rng.normal(size=(n, len(channels)))


def _write(path, n=800, seed=0, channels=CHANNELS):
    label = np.zeros(n, dtype=np.int8)
    Recording(time_base(n), _data(n, seed, channels), channels, label, [""] * n, {}).write(path)
    return path


def _run(argv, capsys):
    return run_cli(capsys, *argv)


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("distill")
    recs = root / "nominal"
    recs.mkdir()
    # Extra channels in a recording are fine: the Teacher's are taken, in its order.
    _write(recs / "a.parquet", seed=0, channels=(*CHANNELS, "cmd.v"))
    _write(recs / "b.parquet", seed=1)
    teacher = make_teacher("pca", CHANNELS, window=8)
    teacher.fit([_data(800, 0), _data(800, 1)], seed=0)
    tdir = root / "teacher"
    tdir.mkdir()
    teacher.save(tdir)
    return root, recs, tdir


def test_distill_writes_a_loadable_student(setup, capsys):
    root, recs, tdir = setup
    out = root / "student.npz"
    argv = ["distill", "--recordings", str(recs), "--teacher", str(tdir), "--out", str(out),
            "--n-aug", "1", "--window", "30", "--kernels", "84", "--seed", "3"]  # fmt: skip
    code, stdout, err = _run(argv, capsys)
    assert code == 0, err
    assert stdout.strip() == str(out)
    assert "held-out windows: Pearson" in err
    s = Student.load(out)
    assert s.channels == CHANNELS and s.config.window == 30 and s.minirocket.n_features == 84
    code, stdout, err = _run([*argv, "--quiet"], capsys)
    assert code == 0 and err == "" and stdout.strip() == str(out)


@pytest.mark.parametrize(
    ("make", "needle"),
    [
        ("missing-recordings", "no such file or folder"),
        ("missing-teacher", "no such Teacher directory"),
        ("channels", "has no channel 'imu.gyro.z'"),
        ("short", "shorter than the window (30 samples)"),
        ("out-dir", "no such directory for the Student file"),
    ],
)
def test_distill_errors_are_one_line(setup, tmp_path, capsys, make, needle):
    _, recs, tdir = setup
    r, t, out = recs, tdir, tmp_path / "s.npz"
    if make == "missing-recordings":
        r = tmp_path / "nope"
    elif make == "missing-teacher":
        t = tmp_path / "noteacher"
    elif make == "channels":
        r = tmp_path / "recs"
        r.mkdir()
        _write(r / "c.parquet", channels=CHANNELS[:3])
    elif make == "short":
        r = tmp_path / "recs"
        r.mkdir()
        _write(r / "c.parquet", n=20)
    elif make == "out-dir":
        out = tmp_path / "no" / "s.npz"
    argv = ["distill", "--recordings", str(r), "--teacher", str(t), "--out", str(out),
            "--window", "30", "--kernels", "84"]  # fmt: skip
    code, _, err = _run(argv, capsys)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert lines[0].startswith("faultbed: error:") and needle in lines[0], lines[0]
    assert not out.exists()
