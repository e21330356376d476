"""The operator's hints: the top channels of each question of `faultbed online`."""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq
from faultbed.detector.online.hints import format_hint, question_hints
from faultbed.models.attribution import head, top_channels
from faultbed.models.student import Student

from tests import cli_helpers
from tests.detector.online.test_online import build_student, make_series
from tests.detector.online.test_resume import OPTIONS, write_recordings


class _Blocks:
    """A stream of two missions served in blocks of 37 rows, so that windows cross
    block boundaries and a mission starts inside a block."""

    def __init__(self, missions: list[np.ndarray]):
        self.sizes = [len(m) for m in missions]
        self.data = np.concatenate(missions)

    def batches(self, start: int = 0, size: int = 37):
        # blocks of 37 rows, whatever size the caller asks for
        for a in range(start, len(self.data), 37):
            yield {"data": self.data[a : a + 37], "label": np.zeros(len(self.data[a : a + 37]))}


def test_each_question_is_explained_within_its_own_mission(tmp_path):
    st = Student.load(build_student(tmp_path / "s.npz"))
    L = st.config.window
    missions = [make_series(1, 300)[0], make_series(2, 250)[0]]
    w = np.array(st.head.w, copy=True)
    w[:5] *= -3.0  # hints use the weights given, not the head's
    asked = np.zeros(550, bool)
    queries = [L - 2, L - 1, 36, 37, 299, 300, 300 + L - 2, 300 + L - 1, 549]
    asked[queries] = True
    got = question_hints(st, w, _Blocks(missions), asked)
    # a step without a full window in its own mission has none (not even from the
    # previous mission's samples)
    assert set(got) == {L - 1, 36, 37, 299, 300 + L - 1, 549}
    for q, top in got.items():
        m, i = (0, q) if q < 300 else (1, q - 300)
        assert top == top_channels(head(st, missions[m], i, w), st.channels, 3), q
    assert question_hints(st, w, _Blocks(missions), np.zeros(550, bool)) == {}


def test_online_writes_a_hint_at_every_question_and_prints_the_first(tmp_path, capsys):
    student = build_student(tmp_path / "student.npz")
    recs = write_recordings(tmp_path, (1500, 900))
    out = tmp_path / "run"
    args = ["--student", str(student), "--out", str(out), *OPTIONS, *map(str, recs)]
    args.remove("--quiet")
    code, stdout, err = cli_helpers.run_cli(capsys, "online", *args)
    assert code == 0, err
    t = pq.read_table(out / "scores.parquet").to_pydict()
    asked = [s for s, a in zip(t["step"], t["asked"], strict=True) if a]
    hinted = [s for s, h in zip(t["step"], t["hint"], strict=True) if h is not None]
    assert asked and hinted == asked
    first = t["hint"][asked[0]]
    assert first.count("%") == 3 and first.split(" ")[0] in ("a", "b", "c")
    assert f"question at step {asked[0]:,}: {first}" in stdout + err
    assert format_hint([("a", 0.5), ("b", 0.25)]) == "a 50%, b 25%"


def test_explain_dir_gets_one_figure_per_question(tmp_path, capsys):
    student = build_student(tmp_path / "student.npz")
    recs = write_recordings(tmp_path, (1500, 900))
    out, figs = tmp_path / "run", tmp_path / "figs"
    args = ["--student", str(student), "--out", str(out), "--explain-dir", str(figs)]
    # random questions at 0.5 % of the steps (the last option given counts): a dozen
    few = [*OPTIONS, "--strategy", "random", "--p", "0.005"]
    code, _, err = cli_helpers.run_cli(capsys, "online", *args, *few, *map(str, recs))
    assert code == 0, err
    t = pq.read_table(out / "scores.parquet").to_pydict()
    asked = [s for s, a in zip(t["step"], t["asked"], strict=True) if a]
    files = sorted(figs.iterdir())
    assert 0 < len(asked) < 60
    assert [f.name for f in files] == [f"question-{s:09d}.png" for s in asked]
    assert all(f.read_bytes().startswith(b"\x89PNG") for f in files)
    # an explain folder that cannot be a folder is refused before the run starts
    (tmp_path / "file").write_text("x")
    bad = ["--student", str(student), "--out", str(tmp_path / "run2"),
           "--explain-dir", str(tmp_path / "file")]  # fmt: skip
    code, _, err = cli_helpers.run_cli(capsys, "online", *bad, *few, *map(str, recs))
    assert code == 2 and "file" in err and not (tmp_path / "run2" / "scores.parquet").exists()


def test_every_alarm_gets_a_hint_and_every_hint_is_in_the_journal(tmp_path, capsys):
    """With an alarm threshold, scores.parquet's alarm column is the scored steps at or
    above it, each alarm's first step (within its mission) is hinted beside the
    questions, the journal keeps every hint, and the summary counts the alarms."""
    import json
    import sqlite3

    student = build_student(tmp_path / "student.npz")
    recs = write_recordings(tmp_path, (1500, 900))
    base = ["--student", str(student), *OPTIONS, *map(str, recs)]
    code, _, err = cli_helpers.run_cli(capsys, "online", "--out", str(tmp_path / "a"), *base)
    assert code == 0, err
    plain = pq.read_table(tmp_path / "a" / "scores.parquet").to_pydict()
    assert all(a is None for a in plain["alarm"])  # no threshold, no alarms
    assert json.loads((tmp_path / "a" / "summary.json").read_text())["alarms"] is None
    thr = float(np.nanquantile(np.array(plain["score"], float), 0.97))
    out = tmp_path / "b"
    args = ["online", "--out", str(out), "--threshold", str(thr), *base]
    args.remove("--quiet")
    code, stdout, err = cli_helpers.run_cli(capsys, *args)
    assert code == 0, err
    t = pq.read_table(out / "scores.parquet").to_pydict()
    score = np.array(t["score"], float)
    L = Student.load(student).config.window
    t_in = np.array(t["t"]) * 50.0
    scored = (np.round(t_in) >= L - 1) & np.isfinite(score)
    alarm = scored & (score >= thr)
    assert t["alarm"] == alarm.tolist()
    starts = np.round(t_in) == 0
    onsets = alarm & ~(np.r_[False, alarm[:-1]] & ~starts)
    assert 0 < onsets.sum() < alarm.sum()
    asked = np.array(t["asked"])
    hinted = np.array([h is not None for h in t["hint"]])
    assert (hinted == (asked | onsets)).all()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["alarms"] == int(onsets.sum()) and summary["alarm_threshold"] == thr
    first = int(np.flatnonzero(onsets & ~asked)[0])
    assert f"alarm at step {first:,}: {t['hint'][first]}" in stdout + err
    with sqlite3.connect(out / "answers.sqlite") as db:
        rows = db.execute("SELECT step, event, hint FROM hints ORDER BY step, event").fetchall()
    want = sorted(
        [(int(q), "question", t["hint"][q]) for q in np.flatnonzero(asked)]
        + [(int(q), "alarm", t["hint"][q]) for q in np.flatnonzero(onsets)]
    )
    assert rows == want
