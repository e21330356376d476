"""`pip install faultbed` without torch / transformers / granite-tsfm (the light install).

A subprocess hides those packages (an import hook raising ImportError, as if they were
not installed) and runs generation, scenarios, export, a dataset build, evaluation
with the classical Teacher and the Student, and the online runtime; none of them may
import the hidden packages, and the TSPulse Teacher must fail with one line naming
the ``faultbed[tspulse]`` extra.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
HIDDEN = ("torch", "transformers", "tsfm_public", "safetensors")

BLOCK = f"""
import sys
class Hide:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in {HIDDEN!r}:
            raise ModuleNotFoundError("hidden by the light-install test: " + name)  # as if absent
sys.meta_path.insert(0, Hide())
"""


def _run(code: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", BLOCK + textwrap.dedent(code)],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=600,
        env={
            "PYTHONPATH": str(ROOT),
            "PATH": "/usr/bin:/bin",
            "OPENBLAS_NUM_THREADS": "1",
            "NUMBA_CACHE_DIR": str(ROOT / ".cache" / "numba"),
        },
    )


def test_everything_but_tspulse_works_without_torch(tmp_path: Path) -> None:
    code = """
    import sys
    from faultbed.detector.cli import main

    def run(*args):
        try:
            main(list(args))
        except SystemExit as exc:
            assert exc.code in (0, None), (args, exc.code)

    run("scenarios", "show", "overload")
    run("generate", "-s", "overload", "--seed", "0", "--duration", "4", "--twin",
        "--out", "gen", "-q")
    run("export", "csv", "gen/overload_seed0.parquet", "--out", "csv", "-q")
    run("dataset", "build", "tiny", "--out", "ds", "-q")
    run("eval", "ds", "--detector", "faultbed.detector.evaluation.adapters:PCATeacher",
        "--detector", "faultbed.detector.evaluation.adapters:Student", "--out", "board", "-q")
    from faultbed.detector.evaluation.adapters import Student
    from faultbed.detector.pipeline.dataset import load_dataset
    from faultbed.scenarios.recording import Recording

    ds = load_dataset("ds")
    st = Student(n_aug=0).fit([Recording.read(ds.path(e)) for e in ds.split("train")])
    st.student.save("student.npz")
    # tau calibrated on the fault-free twin (held-out nominal data), as run does
    run("online", "gen/overload_seed0.parquet", "--student", "student.npz",
        "--calibration", "gen/overload_seed0_twin.parquet", "--out", "online", "-q")
    heavy = sorted(m for m in sys.modules if m.split(".")[0] in HIDDEN)
    print("HEAVY", heavy)
    from faultbed.models.extras import MissingExtra
    from faultbed.models.teacher import make_teacher
    try:
        make_teacher("tspulse", ("a", "b"))
    except MissingExtra as exc:
        print("ERROR", exc)
    """
    r = _run(f"HIDDEN = {HIDDEN!r}\n" + textwrap.dedent(code), tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "HEAVY []" in r.stdout
    err = next(line for line in r.stdout.splitlines() if line.startswith("ERROR"))
    assert "faultbed[tspulse]" in err and "TSPulse Teacher" in err
    for f in ("csv/overload_seed0.csv", "board/leaderboard.md", "online/summary.json",
              "ds/README.md"):  # fmt: skip
        assert (tmp_path / f).is_file(), f


def test_tspulse_cli_is_one_line_naming_the_extra(tmp_path: Path) -> None:
    code = """
    from faultbed.detector.cli import main
    main(["generate", "-s", "nominal", "--seed", "0", "--duration", "2", "--out", "g", "-q"])
    """
    assert _run(code, tmp_path).returncode == 0
    code = """
    from faultbed.detector.cli import main
    main(["teacher", "fit", "--recordings", "g", "--out", "t", "--teacher", "tspulse", "-q"])
    """
    r = _run(code, tmp_path)
    assert r.returncode == 2, r.stderr[-2000:]
    assert r.stderr.strip().count("\n") == 0
    assert "faultbed[tspulse]" in r.stderr and "Traceback" not in r.stderr
