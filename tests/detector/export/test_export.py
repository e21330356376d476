"""``faultbed export``: a Student as plain arrays, a run's results as CSV."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from click.testing import CliRunner
from faultbed.detector.cli.export import command
from faultbed.detector.evaluation.report import write_report
from faultbed.detector.export.jobs import export_results, export_student
from faultbed.models.student import Student, StudentConfig

from tests.detector.evaluation.test_report import _results


@pytest.fixture(scope="module")
def student_file(tmp_path_factory):
    rng = np.random.default_rng(0)
    x = rng.normal(size=(300, 2))
    cfg = StudentConfig(window=20, n_kernels=84, stride=2, channels=("a", "b"))
    s = Student.fit([x], [x[:, 0] ** 2], [np.ones(300)], cfg)
    path = tmp_path_factory.mktemp("st") / "student.npz"
    s.save(path)
    return path, s


def test_student_export_round_trips_every_array(student_file, tmp_path):
    path, s = student_file
    manifest = json.loads(export_student(path, tmp_path / "x").read_text())
    assert manifest["window"] == 20 and manifest["channels"] == ["a", "b"]
    assert manifest["n_features"] == s.n_features
    arr = manifest["arrays"]
    P = np.load(tmp_path / "x" / arr["P"]["npy"], allow_pickle=False)
    assert np.array_equal(P, s.head.P)
    raw = np.fromfile(tmp_path / "x" / arr["w"]["bin"], dtype=arr["w"]["dtype"])
    assert np.array_equal(raw.reshape(arr["w"]["shape"]), s.head.w)
    b = np.load(tmp_path / "x" / "minirocket_biases.npy")
    assert np.array_equal(b, s.minirocket.biases)


def test_results_export_writes_csv(tmp_path):
    res = _results()
    res["teachers"]["pca"]["test_seeds"] = [4, 5, 6, 7]
    write_report(res, tmp_path / "run", None)
    m, p, c = export_results(tmp_path / "run", tmp_path / "csv")
    rows = list(csv.DictReader(open(m)))
    S = res["teachers"]["pca"]["summary"]["methods"]
    assert {r["method"] for r in rows} == set(S)
    row = next(r for r in rows if r["method"] == "uncertainty")
    assert float(row["vus_pr"]) == pytest.approx(S["uncertainty"]["vus_pr"]["mean"])
    assert int(row["seeds"]) == 4
    per = list(csv.DictReader(open(p)))
    assert len(per) == 4 * len(S) and {r["seed"] for r in per} == {"4", "5", "6", "7"}
    curves = list(csv.reader(open(c)))
    assert curves[0][0] == "scored_steps" and len(curves) > 2


def test_cli_errors_are_one_line(tmp_path, student_file):
    r = CliRunner().invoke(command, ["--out", str(tmp_path)])
    assert r.exit_code != 0 and "exactly one of" in r.output
    with pytest.raises(OSError, match="no such Student file"):
        CliRunner().invoke(
            command,
            ["--student", str(tmp_path / "nope.npz"), "--out", str(tmp_path)],
            catch_exceptions=False,
            standalone_mode=False,
        )
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises((ValueError, OSError)):
        export_student(bad, tmp_path / "y")
