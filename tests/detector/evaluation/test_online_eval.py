"""faultbed eval --online and faultbed check: the online method protocol and its gates."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path
from typing import ClassVar

import numpy as np
import pytest
from faultbed.detector.evaluation.gates import check_gates, load_gates
from faultbed.detector.evaluation.online_eval import evaluate_online
from faultbed.detector.pipeline.dataset import build_dataset, load_dataset
from faultbed.scenarios.recording import Recording

from tests.cli_helpers import run_cli

ROOT = Path(__file__).resolve().parents[3]
GUIDE = ROOT / "docs" / "benchmark-your-online-method.md"


@pytest.fixture(scope="module")
def ds(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("online-eval") / "tiny"
    build_dataset("tiny", out)
    return out


class Recorder:
    """Asks every 25th step; records what the runner hands it, to check the protocol."""

    name = "recorder"
    log: ClassVar[list] = []

    def reset(self, channels, units, rate_hz):
        Recorder.log.append(("reset", len(channels), len(units), rate_hz))

    def score_one(self, x):
        Recorder.log.append(("score", x.shape))
        self.k = getattr(self, "k", -1) + 1
        return float(np.nansum(np.abs(x)))

    def wants_label(self):
        return self.k % 25 == 0

    def learn_one(self, step, y):
        Recorder.log.append(("learn", step, y, self.k))


def _labels(ds: Path, seed: int) -> np.ndarray:
    d = load_dataset(ds)
    return np.concatenate(
        [Recording.read(d.path(e)).label for e in d.split("test", twins=False) if e["seed"] == seed]
    )


@pytest.mark.parametrize(("operator", "delay"), [("late", 2.0), ("instant", 0.0)])
def test_answers_arrive_when_the_operator_gives_them(ds, operator, delay):
    """A late answer is delivered right before its arrival step is scored, an instant
    one right after the step it is about; the samples and resets are the recording's."""
    Recorder.log = []
    evaluate_online(ds, [Recorder], operator=operator, delay_s=delay, random_rows=False)
    learns = [e for e in Recorder.log if e[0] == "learn"]
    assert learns
    for _, step, y, last_scored in learns:
        assert y in (0, 1) and step % 25 == 0
        if delay:
            assert last_scored + 1 == step + round(delay * 50)
        else:
            assert last_scored == step
    shapes = {e[1] for e in Recorder.log if e[0] == "score"}
    resets = {e[1:] for e in Recorder.log if e[0] == "reset"}
    assert shapes == {(47,)} and resets == {(47, 47, 50.0)}


def test_answers_match_the_faulty_streams_labels_exactly(ds):
    """With the instant operator and one seed's stream, every answer is that step's label."""

    class Probe(Recorder):
        calls: ClassVar[list] = []

        def reset(self, channels, units, rate_hz):
            Probe.calls.append(("reset",))

        def learn_one(self, step, y):
            Probe.calls.append(("learn", step, y))

    Probe.calls = []
    board = evaluate_online(ds, [Probe], operator="instant", random_rows=False)
    seeds = board.info["test_seeds"]
    lab = _labels(ds, seeds[0])
    d = load_dataset(ds)
    n_val = sum(1 for e in d.split("validation") if e["label"]["fault_steps"] == 0)
    n_mis = sum(1 for e in d.split("test", twins=False) if e["seed"] == seeds[0])
    # calls: validation (n_val resets), then seed 0 faulty (n_mis resets), then its twins
    resets = [i for i, c in enumerate(Probe.calls) if c[0] == "reset"]
    faulty = Probe.calls[resets[n_val] : resets[n_val + n_mis]]
    answers = [(s, y) for c, *rest in faulty if c == "learn" for s, y in [rest]]
    assert answers and all(lab[s] == y for s, y in answers)
    assert any(y == 1 for _, y in answers) and any(y == 0 for _, y in answers)
    row = next(r for r in board.rows if r["name"] == "recorder")
    assert row["answered"]["mean"] == row["asked"]["mean"] > 0


def test_the_guide_example_runs_as_written(tmp_path):
    code = re.search(r"```python\n(.*?)```", GUIDE.read_text(), re.S).group(1)
    cls = code[code.index("class RunningZ") : code.index("\n\nbuild_dataset")]
    assert len(cls.strip().splitlines()) < 40
    # .ci/run gates the same class: the importable copy must not drift from the guide
    assert cls.strip() in (ROOT / "tests" / "data" / "running_z.py").read_text()
    import os

    env = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}
    env.update({k: v for k, v in os.environ.items() if k.startswith(("NUMBA", "OPENBLAS"))})
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=600)  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    assert "| 1 | running z" in r.stdout or "| 2 | running z" in r.stdout
    assert "running z, random at equal answers" in r.stdout
    board = json.loads((tmp_path / "tiny-online" / "leaderboard.json").read_text())
    rows = {x["name"]: x for x in board["rows"]}
    own, rnd = rows["running z"], rows["running z, random at equal answers"]
    # random questions at the method's own number of answers, seed by seed
    assert [s["seed"] for s in own["per_seed"]] == [s["seed"] for s in rnd["per_seed"]]
    assert own["answered"]["mean"] == rnd["answered"]["mean"] > 0
    assert rows["Constant score"]["constant"] is True


class Raises(Recorder):
    name = "raises"

    def score_one(self, x):
        self.k = getattr(self, "k", -1) + 1
        if self.k == 30:
            raise RuntimeError("boom")
        return 0.0


class TwoNumbers(Recorder):
    name = "two"

    def score_one(self, x):
        self.k = 0
        return np.array([1.0, 2.0])


class LateNaN(Recorder):
    name = "late-nan"
    warmup = 10

    def score_one(self, x):
        self.k = getattr(self, "k", -1) + 1
        return float("nan") if self.k == 20 else 0.0


class NoLearn:
    def reset(self, *a):
        pass

    def score_one(self, x):
        return 0.0

    def wants_label(self):
        return False


@pytest.mark.parametrize(
    ("cls", "needle"),
    [
        (Raises, "online method raises: score_one() raised at step 30 of the validation "
                 "recordings (RuntimeError: boom)"),
        (TwoNumbers, "score_one() at step 0 of the validation recordings returned ndarray"),
        (LateNaN, "score_one() is nan at step 20 of the validation recordings (only a "
                  "mission's first warmup - 1 = 9 steps"),
        (NoLearn, "has no learn_one() (an online method has reset, score_one"),
    ],
)  # fmt: skip
def test_a_misbehaving_method_is_one_line_naming_the_step(ds, tmp_path, cls, needle):
    with pytest.raises(ValueError) as err:
        evaluate_online(ds, [cls], out=tmp_path / "board")
    assert needle in str(err.value) and "\n" not in str(err.value)
    assert not (tmp_path / "board").exists()  # nothing half-written


def test_gate_files_and_their_bad_input(tmp_path):
    good = tmp_path / "g.toml"
    good.write_text('[gates]\nvus_pr = { min = 0.5 }\n"vus_pr.lo" = { min = 0.1, max = 1 }\n')
    gates = load_gates(good)
    assert [g.key for g in gates] == ["vus_pr", "vus_pr.lo"]
    board = {
        "rows": [
            {"name": "a", "vus_pr": {"mean": 0.6, "lo": 0.05, "hi": 0.9}},
            {"name": "a, random at equal answers", "vus_pr": {"mean": 0.1, "lo": 0, "hi": 1}},
            {"name": "Constant score", "constant": True, "vus_pr": {"mean": 0.2}},
        ]
    }
    res = check_gates(board, gates)
    assert [(r.gate, r.passed) for r in res] == [("vus_pr", True), ("vus_pr.lo", False)]
    assert res[1].message == "a: vus_pr.lo = 0.05, expected >= 0.1 and <= 1"
    base = {"rows": [{"name": "a", "vus_pr": {"mean": 0.7, "lo": 0.65}}]}
    (b,) = check_gates(board, [], base)
    assert not b.passed and "below the baseline's interval (lower end 0.65)" in b.message
    (b,) = check_gates(board, [], {"rows": [{"name": "a", "vus_pr": {"mean": 0.7, "lo": 0.5}}]})
    assert b.passed
    cases = [
        ("[gates]\nvus = { min = 1 }\n", "[gates] vus: unknown figure 'vus'"),
        ("[gates]\n'vus_pr.median' = { min = 1 }\n", "expected .mean, .lo or .hi"),
        ("[gates]\nvus_pr = 0.5\n", "vus_pr: expected { min = x }"),
        ("[gates]\nvus_pr = { min = nan }\n", "vus_pr.min: expected a finite number"),
        ("[gate]\nvus_pr = { min = 1 }\n", "unknown table or key 'gate'"),
        ("[gates\n", "not valid TOML"),
    ]
    for text, needle in cases:
        bad = tmp_path / "bad.toml"
        bad.write_text(text)
        with pytest.raises(ValueError) as err:
            load_gates(bad)
        assert needle in str(err.value) and "bad.toml" in str(err.value), text


def test_check_exits_1_per_failed_gate_and_writes_junit(ds, tmp_path, capsys, monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT / "tests" / "data"))
    ok, bad = tmp_path / "ok.toml", tmp_path / "bad.toml"
    ok.write_text((ROOT / "tests" / "data" / "gates.toml").read_text())
    bad.write_text("[gates]\nvus_pr = { min = 0.99 }\nquestion_lift = { min = 100 }\n")
    base = [str(ds), "--online", "running_z:RunningZ", "--out", str(tmp_path / "c")]
    code, _, err = run_cli(capsys, "check", *base, "--gates", str(ok), "--junit",
                           str(tmp_path / "ok.xml"))  # fmt: skip
    assert code == 0, err
    assert 'failures="0"' in (tmp_path / "ok.xml").read_text()
    code, _, err = run_cli(capsys, "check", *base, "--gates", str(bad), "--junit",
                           str(tmp_path / "bad.xml"))  # fmt: skip
    assert code == 1
    failed = [line for line in err.splitlines() if line.startswith("faultbed check: FAILED")]
    assert len(failed) == 2 and "running z: vus_pr = " in failed[0]
    xml = (tmp_path / "bad.xml").read_text()
    assert 'tests="2" failures="2"' in xml and "<failure" in xml
    code, _, err = run_cli(capsys, "check", *base)
    assert code == 2 and "--gates FILE and/or --baseline" in err


def test_river_learners_are_rows_of_the_same_leaderboard(ds):
    pytest.importorskip("river")
    from faultbed.detector.evaluation.river_adapters import HalfSpaceTrees, LogisticOnAnswers

    board = evaluate_online(ds, [HalfSpaceTrees, LogisticOnAnswers], operator="instant")
    rows = {r["name"]: r for r in board.rows}
    hst, lr = rows["river HalfSpaceTrees"], rows["river logistic regression on answers"]
    assert hst["asked"]["mean"] == 0  # unsupervised: it never asks, and has no random row
    assert "river HalfSpaceTrees, random at equal answers" not in rows
    assert lr["answered"]["mean"] > 0
    assert (
        rows["river logistic regression on answers, random at equal answers"]["answered"]["mean"]
        == lr["answered"]["mean"]
    )
    for r in (hst, lr):
        assert 0 <= r["vus_pr"]["mean"] <= 1


STUDENT_CHANNELS = ("battery.current", "battery.voltage", "wheel.fl.current", "imu.gyro.z")


@pytest.fixture(scope="module")
def student(ds, tmp_path_factory) -> Path:
    """A tiny Student on four channels of the tiny dataset's training missions."""
    from faultbed.models.student import Student, StudentConfig

    d = load_dataset(ds)
    recs = [Recording.read(d.path(e)) for e in d.split("train")]
    cols = [list(recs[0].channels).index(c) for c in STUDENT_CHANNELS]
    xs = [r.data[:, cols] for r in recs]
    ys = [np.convolve(np.abs(x[:, 0] - x[:, 0].mean()), np.ones(8) / 8, "same") for x in xs]
    cfg = StudentConfig(window=16, n_kernels=84, stride=2, fit_windows=64,
                        channels=STUDENT_CHANNELS, level_features=False)  # fmt: skip
    path = tmp_path_factory.mktemp("student") / "student.npz"
    Student.fit(xs, ys, [np.ones(len(y)) for y in ys], cfg, seed=0).save(path)
    return path


def test_faultbeds_student_is_a_row_through_the_same_interface(ds, student):
    from faultbed.detector.evaluation.online_adapters import StudentMethod

    board = evaluate_online(
        ds,
        [(StudentMethod, {"student": student, "tau": 1e-4}),
         (StudentMethod, {"student": student, "strategy": "none"})],
        operator="instant",
    )  # fmt: skip
    rows = {r["name"]: r for r in board.rows}
    unc = rows["faultbed Student, uncertainty"]
    static = rows["faultbed Student, none"]
    assert unc["answered"]["mean"] > 0 and static["asked"]["mean"] == 0
    rnd = rows["faultbed Student, uncertainty, random at equal answers"]
    assert rnd["answered"]["mean"] == unc["answered"]["mean"]
    assert unc["vus_pr"]["mean"] != static["vus_pr"]["mean"]  # the answers moved the head


def test_the_student_method_scores_as_the_online_detector_does(ds, student):
    """Driven by the runner, without questions, it gives OnlineDetector's own scores."""
    from faultbed.detector.evaluation.online_adapters import StudentMethod
    from faultbed.detector.online.detector import OnlineDetector
    from faultbed.models.student import Student

    d = load_dataset(ds)
    fe = [e for e in d.split("test", twins=False) if e["seed"] == min(e["seed"] for e in
          d.split("test", twins=False))]  # fmt: skip
    recs = [Recording.read(d.path(e)) for e in fe]
    m = StudentMethod(student, strategy="none")
    det = OnlineDetector(Student.load(student), "none")
    cols = [list(recs[0].channels).index(c) for c in STUDENT_CHANNELS]
    mine, own = [], []
    for i, r in enumerate(recs):
        m.reset(list(r.channels), [""] * len(r.channels), 50.0)
        if i:
            det.new_mission()
        for row in r.data:
            mine.append(m.score_one(row))
            own.append(det.step(row[cols]).score)
    assert np.array_equal(np.array(mine), np.array(own), equal_nan=True)
    with pytest.raises(ValueError, match=r"lacks the Student's channel 'battery\.current'"):
        m.reset(["a", "b"], ["", ""], 50.0)


def test_method_options_in_the_spec_and_their_bad_forms():
    from faultbed.detector.evaluation.online_eval import parse_method

    spec = "faultbed.detector.evaluation.river_adapters:HalfSpaceTrees"
    cls, opts = parse_method(f"{spec}(n_trees=5, height=3, seed=2)")
    assert cls.__name__ == "HalfSpaceTrees" and opts == {"n_trees": 5, "height": 3, "seed": 2}
    assert parse_method(spec) == (cls, {})
    for bad, needle in (
        (f"{spec}(n_trees)", "expected key=value"),
        (f"{spec}(n_trees=1, n_trees=2)", "given twice"),
        (f"{spec}(1x=2)", "expected key=value"),
        ("nomodule:Nope(a=1)", "cannot import nomodule"),
    ):
        with pytest.raises(ValueError, match=needle):
            parse_method(bad)


class Stateless(Recorder):
    """No state_dict: resumed from its last finished replay; counts its scores."""

    name = "stateless"
    scored: ClassVar[int] = 0

    def score_one(self, x):
        Stateless.scored += 1
        return super().score_one(x)


def _crashing_student():
    from faultbed.detector.evaluation.online_adapters import StudentMethod

    class CrashOnce(StudentMethod):
        """The Student, with a process-wide count of its scores and a Ctrl-C at one."""

        scored: ClassVar[int] = 0
        crash_at: ClassVar[int | None] = None

        def score_one(self, x):
            CrashOnce.scored += 1
            if CrashOnce.scored == CrashOnce.crash_at:
                raise KeyboardInterrupt
            return super().score_one(x)

    return CrashOnce


def test_the_guides_checkpoint_methods_pass_the_contract_check():
    """The guide's state_dict / load_state_dict, added to its RunningZ, resume it bit for
    bit; a state that forgets the learnt offset is caught by the check."""
    from faultbed.detector.evaluation.online_eval import check_resumable

    text = GUIDE.read_text()
    code = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    cls = code[code.index("class RunningZ") : code.index("\n\nbuild_dataset")]
    section = text[text.index("## Checkpoints") :]
    state = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    space: dict = {"np": np}
    exec(cls + "\n" + state, space)
    check_resumable(space["RunningZ"])
    exec(cls + "\n" + state.replace('float(state["offset"])', "0.0"), space)
    with pytest.raises(ValueError, match="scores differ from an uninterrupted run's"):
        check_resumable(space["RunningZ"])


def test_an_interrupted_evaluation_resumes_to_the_same_leaderboard(ds, student, tmp_path):
    """Ctrl-C half-way, then resume: the rows an uninterrupted run gives, the finished
    replays read back (the stateless method scores nothing again), the Student resumed
    at its last mission seam (at most one mission scored twice), and no checkpoints
    left once the leaderboard is written."""
    crash = _crashing_student()
    methods = [Stateless, (crash, {"student": student, "tau": 1e-4})]
    kw = {"operator": "late", "delay_s": 0.5}
    whole = evaluate_online(ds, methods, **kw)
    n, n_stateless = crash.scored, Stateless.scored
    longest = max(
        len(Recording.read(load_dataset(ds).path(e)).data) for e in load_dataset(ds).entries
    )
    folder = tmp_path / "checkpoints"
    crash.scored, crash.crash_at, Stateless.scored = 0, n // 2, 0
    with pytest.raises(KeyboardInterrupt):
        evaluate_online(ds, methods, **kw, checkpoint=folder, checkpoint_every_s=0)
    assert (folder / "run.json").is_file()
    assert list(folder.glob("1-*/*.part.npz")) and list(folder.glob("0-*/*.done.npz"))
    with pytest.raises(ValueError, match="holds the checkpoints of an interrupted evaluation"):
        evaluate_online(ds, methods, **kw, checkpoint=folder)
    with pytest.raises(ValueError, match="checkpoints are of another evaluation"):
        evaluate_online(ds, methods, **kw, seed=1, checkpoint=folder, resume=True)
    from faultbed.files import FolderLock

    with FolderLock(folder / ".lock"), pytest.raises(ValueError, match="in use by another"):
        evaluate_online(ds, methods, **kw, checkpoint=folder, resume=True)
    crash.scored, crash.crash_at, Stateless.scored = 0, None, 0
    again = evaluate_online(ds, methods, **kw, checkpoint=folder, resume=True)
    assert json.dumps(again.rows, sort_keys=True) == json.dumps(whole.rows, sort_keys=True)
    assert Stateless.scored == 0 < n_stateless
    assert n - n // 2 < crash.scored + 1 <= n - n // 2 + longest
    assert not folder.exists()


def test_the_student_method_checkpoints_and_the_checks_bad_forms(ds, student):
    from faultbed.detector.evaluation.online_adapters import StudentMethod
    from faultbed.detector.evaluation.online_eval import check_online_method, check_resumable

    d = load_dataset(ds)
    seed = min(e["seed"] for e in d.split("test", twins=False))
    recs = [Recording.read(d.path(e)) for e in d.split("test", twins=False) if e["seed"] == seed]
    check_resumable(
        StudentMethod, {"student": student, "tau": 1e-4},
        missions=[r.data for r in recs], label=np.concatenate([r.label for r in recs]),
        channels=recs[0].channels, operator="late", delay_s=0.5,
    )  # fmt: skip

    class LosesItsHead(StudentMethod):
        def load_state_dict(self, state):
            super().load_state_dict({k: v for k, v in state.items() if "head.w" not in k})

    with pytest.raises(ValueError) as err:
        check_resumable(LosesItsHead, {"student": student},
                        missions=[r.data for r in recs], channels=recs[0].channels)  # fmt: skip
    assert "load_state_dict() raised on the checkpoint" in str(err.value)

    class HalfPair(Recorder):
        def state_dict(self):
            return {}

    with pytest.raises(ValueError, match=r"has state_dict\(\) but no load_state_dict\(\)"):
        check_online_method(HalfPair, "HalfPair")

    class Pickly(Recorder):
        name = "pickly"

        def state_dict(self):
            return {"model": object()}

        def load_state_dict(self, state):
            pass

    with pytest.raises(ValueError, match=r"state_dict\(\)\['model'\] is not an array"):
        check_resumable(Pickly)


def test_eval_online_resume_from_the_command_line(ds, tmp_path, capsys, monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT / "tests" / "data"))
    out = tmp_path / "board"
    base = ["eval", str(ds), "--online", "running_z:RunningZ", "--out", str(out)]
    code, _, err = run_cli(capsys, *base, "--resume")
    assert code == 2 and "--resume: no checkpoints of an evaluation in" in err
    assert len(err.strip().splitlines()) == 1
    code, _, err = run_cli(capsys, *base)
    assert code == 0, err
    assert (out / "leaderboard.json").is_file() and not (out / "checkpoints").exists()
    code, _, err = run_cli(capsys, "eval", str(ds), "--detector", "x:Y", "--resume",
                           "--out", str(out))  # fmt: skip
    assert code == 2 and "--resume goes with --online" in err


class AsksOnOneSeed(Recorder):
    """Asks once, in the first test seed's faulty stream only (the third instance
    built: the name probe, the validation recordings, then that stream)."""

    name = "asks once"
    built: ClassVar[int] = 0

    def __init__(self):
        AsksOnOneSeed.built += 1
        self.mine = AsksOnOneSeed.built == 3

    def wants_label(self):
        return self.mine and self.k == 100


def test_a_method_asking_on_some_seeds_only_has_a_random_row_on_every_seed(ds):
    AsksOnOneSeed.built = 0
    board = evaluate_online(ds, [AsksOnOneSeed], operator="instant")
    rows = {r["name"]: r for r in board.rows}
    own, rnd = rows["asks once"], rows["asks once, random at equal answers"]
    seeds = board.info["test_seeds"]
    assert len(seeds) > 1
    assert [p["seed"] for p in own["per_seed"]] == [p["seed"] for p in rnd["per_seed"]] == seeds
    assert own["answered"]["mean"] == rnd["answered"]["mean"] == 1 / len(seeds)


def test_a_question_whose_late_answer_is_due_after_the_stream_is_dropped(ds):
    """The recorder asks every 25th step, one question at a time; with answers 2 s late
    its last question of a stream comes too late: dropped, not answered. Random at
    equal answers asks as many questions as it had answers."""
    board = evaluate_online(ds, [Recorder], operator="late", delay_s=2.0)
    rows = {r["name"]: r for r in board.rows}
    own, rnd = rows["recorder"], rows["recorder, random at equal answers"]
    assert own["answered"]["mean"] + own["dropped"]["mean"] == own["asked"]["mean"]
    assert own["dropped"]["mean"] > 0
    assert rnd["answered"]["mean"] == own["answered"]["mean"] and rnd["dropped"]["mean"] == 0
    assert "| dropped |" in board.markdown()
