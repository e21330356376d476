"""faultbed eval: the detector protocol, stored scores, the leaderboard and the guide."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from faultbed.detector.cli import main
from faultbed.detector.evaluation.evaluate import ScoreFiles, evaluate, load_detector
from faultbed.detector.pipeline.dataset import build_dataset, load_dataset

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def ds(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("eval") / "tiny"
    build_dataset("tiny", out)
    return out


def read(d, e):
    """A recording as eval hands it to a detector (ground truth removed)."""
    from faultbed.detector.evaluation.evaluate import _blind
    from faultbed.scenarios.recording import Recording

    return _blind(Recording.read(d.path(e)), e)


class Level:
    """Causal: distance of the battery voltage from its training mean."""

    causal = True
    name = "level"

    def fit(self, recordings):
        self.i = recordings[0].channels.index("battery.voltage")
        self.mu = float(np.mean(np.concatenate([r.data[:, self.i] for r in recordings])))

    def score(self, recording):
        assert not recording.label.any() and not any(recording.fault)  # blinded
        assert "scenario" not in recording.meta
        return np.abs(recording.data[:, self.i] - self.mu)


class Lookahead(Level):
    """Claims causal but reads the future: the check must catch it."""

    name = "lookahead"

    def score(self, recording):
        s = super().score(recording)
        return np.r_[s[1:], s[-1]] + s.mean()


@pytest.mark.exact
def test_leaderboard_rows_and_files(ds: Path, tmp_path: Path) -> None:
    board = evaluate(ds, [Level(), Lookahead()], out=tmp_path / "b")
    rows = {r["name"]: r for r in board.rows}
    assert set(rows) == {"level", "lookahead", "Constant score"}
    assert rows["level"]["causal_check"] == "passed"
    assert rows["lookahead"]["causal_check"] == "failed"
    assert rows["Constant score"]["vus_pr"]["n"] == 3  # three test seeds
    assert set(rows["level"]["per_kind"]) == {"power_drain", "overload", "gnss_jamming"}
    # a power drain pulls the battery voltage: the level detector beats the constant
    pd = rows["level"]["per_kind"]["power_drain"]["vus_pr"]["mean"]
    assert pd > rows["Constant score"]["per_kind"]["power_drain"]["vus_pr"]["mean"]
    # threshold: the 99.9 % quantile of the fault-free validation scores
    d = load_dataset(ds)
    det = Level()
    det.fit([read(d, e) for e in d.split("train")])
    val = [e for e in d.split("validation") if e["label"]["fault_steps"] == 0]
    ref = np.quantile(np.concatenate([det.score(read(d, e)) for e in val]), 0.999)
    assert rows["level"]["threshold"] == pytest.approx(ref)
    doc = json.loads((tmp_path / "b" / "leaderboard.json").read_text())
    assert [r["name"] for r in doc["rows"]] == [r["name"] for r in board.rows]
    md = (tmp_path / "b" / "leaderboard.md").read_text()
    assert "True (check failed)" in md and "| power_drain |" not in md.split("##")[0]
    assert (tmp_path / "b" / "leaderboard.png").read_bytes()[:4] == b"\x89PNG"
    # the constant score is the reference row, after the ranked ones, without a rank
    table = [ln for ln in md.split("##")[0].splitlines() if ln.startswith("| ")][1:]
    assert [ln.split(" | ")[0] for ln in table] == ["| 1", "| 2", "| ref"]
    assert "*Constant score*" in table[-1]


def test_the_demo_dataset_has_a_realistic_anomaly_ratio(ds: Path) -> None:
    """With faults over ~60 % of the scored steps, the constant score beat every first
    detector a user tried (the new-user issue): a fifth is what a benchmark should have."""
    board = evaluate(ds, [Level()])
    const = next(r for r in board.rows if r.get("constant"))
    # the constant score's VUS-PR is the share of fault steps among the scored ones
    assert 0.1 < const["vus_pr"]["mean"] <= 0.25
    d = load_dataset(ds)
    faulty = [e for e in d.split("test") if not e["twin"]]
    assert len(faulty) == 9 and all(0 < e["label"]["ratio"] <= 0.2 for e in faulty)


def test_score_files_equal_the_detector(ds: Path, tmp_path: Path) -> None:
    d = load_dataset(ds)
    det = Level()
    det.fit([read(d, e) for e in d.split("train")])
    folder = tmp_path / "scores"
    folder.mkdir()
    for i, e in enumerate(x for x in d.entries if x["split"] != "train"):
        s = det.score(read(d, e))
        stem = Path(e["file"]).stem
        if i % 2:
            np.save(folder / f"{stem}.npy", s)
        else:
            (folder / f"{stem}.csv").write_text("score\n" + "\n".join(repr(float(v)) for v in s))
    a = {r["name"]: r for r in evaluate(ds, [Level()]).rows}["level"]
    b = {r["name"]: r for r in evaluate(ds, [ScoreFiles(folder)]).rows}["scores from scores"]
    assert b["vus_pr"] == a["vus_pr"] and b["false_alarms_per_h"] == a["false_alarms_per_h"]
    # a missing file, a wrong length: one line naming the recording
    twin_csv = next(folder.glob("*_twin.csv"))
    twin_csv.unlink()
    victim = twin_csv.with_suffix(".npy")
    np.save(victim, np.zeros(3))
    with pytest.raises(ValueError, match=re.escape(victim.stem) + ".*3 values"):
        evaluate(ds, [ScoreFiles(folder)])
    victim.unlink()
    with pytest.raises(OSError, match=re.escape(victim.name) + ": missing"):
        evaluate(ds, [ScoreFiles(folder)])


def test_bad_detectors(ds: Path, capsys) -> None:
    class NoCausal:
        def fit(self, r): ...
        def score(self, r): ...

    class Nan(Level):
        def score(self, recording):
            s = super().score(recording)
            s[7] = np.nan
            return s

    with pytest.raises(ValueError, match="causal = True or False"):
        evaluate(ds, [NoCausal()])
    with pytest.raises(ValueError, match="not finite at step 7"):
        evaluate(ds, [Nan()])
    nope = "faultbed.detector.evaluation.adapters:Nope"
    for spec, needle in (("nocolon", "module:Class"), (nope, "has no Nope"),
                         ("no_such_mod:X", "cannot import")):  # fmt: skip
        with pytest.raises(ValueError, match=needle):
            load_detector(spec)
    with pytest.raises(SystemExit) as ex:
        main(["eval", str(ds), "--detector", "no_such_mod:X", "--out", str(ds / "x")])
    assert ex.value.code == 2 and capsys.readouterr().err.count("\n") == 1
    with pytest.raises(SystemExit) as ex:
        spec = "faultbed.detector.evaluation.adapters:PCATeacher"
        main(["eval", str(ds.parent), "--detector", spec, "--out", str(ds / "x")])
    assert ex.value.code == 2 and "not a faultbed dataset" in capsys.readouterr().err


def test_adapters_through_the_cli(ds: Path, tmp_path: Path, capsys) -> None:
    pytest.importorskip("pyod")
    specs = ["IForest", "ECOD", "KMeansAD", "PCATeacher", "Student"]
    args = ["eval", str(ds), "--out", str(tmp_path / "b"), "-q"]
    for s in specs:
        args += ["--detector", f"faultbed.detector.evaluation.adapters:{s}"]
    main(args)
    doc = json.loads((tmp_path / "b" / "leaderboard.json").read_text())
    rows = {r["name"]: r for r in doc["rows"]}
    assert len(rows) == 6
    for name, r in rows.items():
        assert 0 <= r["vus_pr"]["mean"] <= 1, name
        if r["causal"]:
            assert r["causal_check"] == "passed", name  # the claims are true
    assert rows["PyOD ECOD"]["causal"] is False
    assert "| rank | detector |" in capsys.readouterr().out


def test_the_guide_example_runs_as_written(tmp_path: Path) -> None:
    pytest.importorskip("pyod")
    text = (ROOT / "docs" / "benchmark-your-detector.md").read_text()
    code = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    assert len(code.strip().splitlines()) <= 20
    env = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}
    import os

    env.update({k: v for k, v in os.environ.items() if k.startswith(("NUMBA", "OPENBLAS"))})
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=600)  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    assert "max \\|z\\| over channels" in r.stdout and "| ref | *Constant score* |" in r.stdout
    assert (tmp_path / "tiny-board" / "leaderboard.json").is_file()


SHIFTED = """
[suite]
name = "tiny-shift"
duration_s = 12.0
twins = true
[splits.train]
scenarios = ["nominal"]
seeds = [0, 1]
[splits.validation]
scenarios = ["nominal"]
seeds = [50]
[[splits.test]]
scenarios = ["{tiny}"]
seeds = [100, 101, 102]
[[splits.test]]
scenarios = ["{tiny}"]
seeds = [101]
condition = "soc_low"
conditions = {{ battery_soc = [0.35, 0.45] }}
"""


def test_a_suites_shifted_test_group_is_its_own_axis_of_the_leaderboard(ds, tmp_path):
    """A test group with `condition` and `conditions` (docs/datasets.md) builds the same
    missions under other nominal conditions, with their own twins; eval keeps them out of
    the leaderboard's figures and reports them against the same seeds unshifted."""
    from faultbed.scenarios.recording import Recording

    tiny = ROOT / "detector" / "pipeline" / "suites" / "scenarios" / "benchmark_tiny.toml"
    suite = tmp_path / "shift.toml"
    suite.write_text(SHIFTED.format(tiny=tiny))
    out = tmp_path / "ds"
    build_dataset(suite, out)
    d = load_dataset(out)
    shifted = d.split("test", shifted=True)
    assert shifted and all(e["condition"] == "soc_low" for e in shifted)
    assert {e["seed"] for e in shifted} == {101}
    for e in shifted:
        assert "@soc_low_" in e["file"]
        if e["twin_file"]:  # a shifted mission's twin is shifted too
            assert "@soc_low_" in e["twin_file"]
        soc0 = Recording.read(d.path(e)).channel("battery.soc")[0]
        assert 0.35 <= soc0 <= 0.45, (e["file"], soc0)
    assert not any("condition" in e for e in d.split("test", shifted=False))
    assert len(d.split("test")) == len(shifted) + len(d.split("test", shifted=False))
    assert (
        "benchmark_tiny @ soc_low (battery_soc = [0.35, 0.45])" in (out / "README.md").read_text()
    )

    board = evaluate(out, [Level()], out=tmp_path / "board")
    # the leaderboard's figures are those of the unshifted missions alone (= tiny)
    plain = evaluate(ds, [Level()])
    assert [r["vus_pr"] for r in board.rows] == [r["vus_pr"] for r in plain.rows]
    sh = board.info["shift"]
    assert sh["conditions"] == ["reference", "soc_low"] and sh["seeds"] == [101]
    lvl = sh["summary"]["soc_low"]["level"]
    assert lvl["auroc"].keys() == {"gnss_jamming", "overload", "power_drain"}
    assert all(0 <= a["mean"] <= 1 for a in lvl["auroc"].values())
    # the battery voltage's distance from its training mean sits above the threshold
    # on every step of a low-charge twin: one alarm per 12 s twin mission, never ending
    fa = lvl["false_alarms_per_h"]
    assert fa["mean"] == pytest.approx(3600 / 12.0) and lvl["alarm_ratio"] is not None
    assert lvl["alarm_share"]["mean"] == 1.0  # what the onset rate alone hides
    assert sh["summary"]["reference"]["level"]["alarm_share"]["mean"] < 0.5
    md = (tmp_path / "board" / "leaderboard.md").read_text()
    assert "## Nominal shift" in md and "| soc_low | level |" in md


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        ("conditions = { battery_soc = [0.35, 0.45] }", "condition: expected a name"),
        ('condition = "cold"', "conditions: expected a table of mission fields"),
        ('condition = "reference"\nconditions = { ambient_temp_c = 5.0 }', "not 'reference'"),
        ('condition = "odd"\nconditions = { batery_soc = 0.4 }', "conditions.batery_soc"),
        ('condition = "x"\nconditions = { ambient_temp_c = 5.0 }\nseeds = [7]', "none of [7]"),
    ],
)
def test_a_bad_shifted_group_is_one_line_naming_the_file_and_key(tmp_path, extra, needle):
    from faultbed.detector.pipeline.dataset import load_suite

    tiny = ROOT / "detector" / "pipeline" / "suites" / "scenarios" / "benchmark_tiny.toml"
    # the shifted table as far as its scenarios: each case adds its own keys
    text = SHIFTED.format(tiny=tiny).split("seeds = [101]\n")[0] + extra + "\n"
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match=re.escape(needle)) as exc:
        load_suite(path)
    assert str(path) in str(exc.value) and "[splits.test] #2" in str(exc.value)
    assert "\n" not in str(exc.value)
