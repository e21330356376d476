"""faultbed dataset build: suites, splits, manifest, resume, kills, engines (Ray too)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from faultbed.detector.cli import main
from faultbed.detector.pipeline.dataset import (
    build_dataset,
    load_dataset,
    load_suite,
    read_manifest,
)
from faultbed.scenarios.recording import Recording
from faultbed.scenarios.truth import ground_truth

from tests.cli_helpers import sigint_at_default

ROOT = Path(__file__).resolve().parents[3]
MINI = """
[suite]
name = "mini"
duration_s = {dur}

[splits.train]
scenarios = ["nominal"]
seeds = [0]

[splits.validation]
scenarios = ["nominal"]
seeds = [50]

[splits.test]
scenarios = ["{scen}"]
first_seed = 100
count = {count}
"""


def suite(tmp_path: Path, dur: float = 2.0, count: int = 1, body: str | None = None) -> Path:
    scen = ROOT / "detector" / "pipeline" / "suites" / "scenarios" / "benchmark_tiny.toml"
    p = tmp_path / "mini.toml"
    p.write_text(body or MINI.format(dur=dur, scen=scen, count=count))
    return p


def sha(p: Path) -> str:
    import hashlib

    return hashlib.sha256(p.read_bytes()).hexdigest()


def test_builtin_suites_are_valid_and_disjoint() -> None:
    for name in ("tiny", "small", "large"):
        s = load_suite(name)
        seeds = s.simulator_seeds()
        assert set(seeds) == {"train", "validation", "test"}
        for a in seeds:
            for b in seeds:
                if a < b:
                    assert not set(seeds[a]) & set(seeds[b])
    small = load_suite("small").jobs()
    kinds = {j.faults for j in small if j.faults}
    assert len(kinds) == 15  # the 12 original kinds, the sensor fault, two actuator ones
    assert {"sensor", "wheel_lock", "motor_saturation"} <= kinds
    assert sum(j.twin for j in small) == sum(bool(j.faults) for j in small if not j.twin)


@pytest.mark.parametrize(
    ("body", "needle"),
    [
        ("[suite]\nname='x'\nbogus=1\n[splits.train]\nscenarios=['nominal']\nseeds=[0]\n",
         "unknown key 'bogus'"),
        ("[splits.train]\nscenarios=['nominal']\nseeds=[0]\n", "[splits.test] is missing"),
        ("[splits.train]\nscenarios=['overload']\nseeds=[0]\n"
         "[splits.test]\nscenarios=['overload']\nseeds=[1]\n", "has faults"),
        ("[splits.train]\nscenarios=['nominal']\nseeds=[0, 0]\n"
         "[splits.test]\nscenarios=['overload']\nseeds=[1]\n", "listed twice"),
        ("[splits.train]\nscenarios=['nominal']\nseeds=[1000]\n"
         "[splits.test]\nscenarios=['paper_test_set']\nseeds=[0]\n",
         "train and test missions share simulator seed 1000"),
        ("[splits.train]\nscenarios=['nominal']\nfirst_seed=0\n"
         "[splits.test]\nscenarios=['overload']\nseeds=[1]\n", "first_seed = N and count = K"),
        ("[splits.train]\nscenarios=['no_such']\nseeds=[0]\n"
         "[splits.test]\nscenarios=['overload']\nseeds=[1]\n", "unknown scenario 'no_such'"),
        ("[splits]\nholdout={scenarios=['nominal'], seeds=[0]}\n", "unknown split 'holdout'"),
        ("[splits.train\n", "invalid TOML"),
    ],
)  # fmt: skip
def test_bad_suites_are_one_line_errors(tmp_path: Path, body: str, needle: str, capsys) -> None:
    p = suite(tmp_path, body=body)
    with pytest.raises(ValueError, match=r"mini\.toml") as exc:
        load_suite(p)
    assert needle in str(exc.value)
    out = tmp_path / "ds"
    with pytest.raises(SystemExit) as ex:
        main(["dataset", "build", str(p), "--out", str(out)])
    assert ex.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and needle in err
    assert not out.exists()  # validated before anything is created


@pytest.mark.exact
def test_build_manifest_card_and_resume(tmp_path: Path) -> None:
    p = suite(tmp_path)
    out = tmp_path / "ds"
    rep = build_dataset(p, out)
    assert (rep.written, rep.kept, rep.total) == (8, 0, 8)
    ds = load_dataset(out, verify=True)
    files = [e["file"] for e in ds.entries]
    assert files[:2] == ["train/nominal_seed0.parquet", "validation/nominal_seed50.parquet"]
    for e in ds.entries:
        assert sha(out / e["file"]) == e["sha256"]
        assert e["n_samples"] == 100 and e["duration_s"] == 2.0
    faulty = [e for e in ds.entries if e["faults"]]
    assert {e["faults"] for e in faulty} == {"power_drain", "overload", "gnss_jamming"}
    for e in faulty:
        tw = next(x for x in ds.entries if x["file"] == e["twin_file"])
        assert tw["twin"] and tw["twin_of"] == e["file"] and tw["label"]["fault_steps"] == 0
        assert e["label"]["fault_steps"] > 0 and e["label"]["windows"] == 1
        assert e["sim_seed"] == tw["sim_seed"]
        # the ground truth beside it, the same as from the two recordings directly
        truth = json.loads((out / e["file"]).with_suffix(".truth.json").read_text())
        direct = ground_truth(Recording.read(out / e["file"]), Recording.read(out / tw["file"]))
        assert truth["twin"] == Path(tw["file"]).name
        assert truth["windows"] == json.loads(json.dumps(direct["windows"]))
        assert truth["observable_runs"] == direct["observable_runs"]
    assert not list((out / "train").glob("*.truth.json"))  # no fault, no twin, no truth
    card = (out / "README.md").read_text()
    assert "| `battery.voltage` | V |" in card and "faultbed dataset: mini" in card
    assert "resistance_ohm = 4.0" in card and "| test |" in card
    info = json.loads((out / "dataset.json").read_text())
    assert info["faultbed_version"] and info["simulator_seeds"]["train"] == [0]

    before = {f: sha(out / f) for f in files}
    # a deleted file, a corrupted file, a torn last manifest line, a stale temp file
    (out / files[3]).unlink()
    bad = out / files[4]
    bad.write_bytes(bad.read_bytes()[:-10])
    man = out / "manifest.jsonl"
    lines = man.read_bytes().splitlines(keepends=True)
    man.write_bytes(b"".join(lines[:-1]) + lines[-1][:20])
    (out / "test" / ".x.parquet.abc.tmp").write_bytes(b"junk")
    rep = build_dataset(p, out)
    assert rep.written == 3 and rep.kept == 5  # deleted, corrupted, torn entry
    assert {f: sha(out / f) for f in files} == before
    assert not list(out.glob("*/.*.tmp"))
    assert [e["file"] for e in read_manifest(man)] == files
    assert build_dataset(p, out).written == 0


def test_other_suite_or_folder_refused(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    build_dataset(suite(tmp_path), out)
    with pytest.raises(ValueError, match="another suite"):
        build_dataset(suite(tmp_path, dur=3.0), out)
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "x").write_text("")
    with pytest.raises(OSError, match="holds no dataset"):
        build_dataset(suite(tmp_path), junk)


@pytest.mark.exact
def test_jobs_and_ray_give_the_same_bytes(tmp_path: Path) -> None:
    pytest.importorskip("ray")
    p = suite(tmp_path)
    one, two, ray = tmp_path / "one", tmp_path / "two", tmp_path / "ray"
    build_dataset(p, one)
    build_dataset(p, two, jobs=2)
    build_dataset(p, ray, jobs=2, ray="local")  # a local Ray instance with 2 CPUs
    m1 = (one / "manifest.jsonl").read_bytes()
    assert (two / "manifest.jsonl").read_bytes() == m1
    assert (ray / "manifest.jsonl").read_bytes() == m1
    for e in read_manifest(one / "manifest.jsonl"):
        assert (ray / e["file"]).read_bytes() == (one / e["file"]).read_bytes()


BLOCK = """
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in {blocked!r}:
            raise ModuleNotFoundError("blocked: " + name)
sys.meta_path.insert(0, Block())
"""


def test_ray_missing_is_one_line_naming_the_extra(tmp_path: Path) -> None:
    code = BLOCK.format(blocked=("ray",)) + textwrap.dedent(
        f"""
        from faultbed.detector.cli import main
        main(["dataset", "build", "tiny", "--out", {str(tmp_path / "d")!r}, "--ray", "local"])
        """
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().count("\n") == 0
    assert "faultbed[ray]" in r.stderr
    assert not (tmp_path / "d").exists()


@pytest.mark.exact
@pytest.mark.parametrize(
    "sig",
    [signal.SIGTERM, pytest.param(signal.SIGINT, marks=pytest.mark.slow)],
    ids=["kill-TERM", "ctrl-C"],
)
def test_signal_stops_workers_and_resume_completes(tmp_path: Path, sig: int) -> None:
    """SIGTERM to the parent, or SIGINT to the whole process group (a Ctrl-C)."""
    psutil = pytest.importorskip("psutil")
    p = suite(tmp_path, dur=3.0, count=2)  # 14 recordings
    out = tmp_path / "ds"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    cmd = [sys.executable, "-m", "faultbed",
           "dataset", "build", str(p), "--out", str(out), "--jobs", "2", "-q"]  # fmt: skip
    proc = subprocess.Popen(
        cmd, env=env, stderr=subprocess.PIPE, text=True, start_new_session=True,
        preexec_fn=sigint_at_default,
    )  # fmt: skip
    man = out / "manifest.jsonl"
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None:
        if man.is_file() and len(read_manifest(man)) >= 2:
            break
        time.sleep(0.05)
    assert proc.poll() is None, proc.stderr.read()
    kids = psutil.Process(proc.pid).children(recursive=True)
    assert kids  # the worker processes
    if sig == signal.SIGINT:
        os.killpg(proc.pid, sig)
    else:
        proc.send_signal(sig)
    rc = proc.wait(timeout=60)
    assert rc == 128 + sig
    _, alive = psutil.wait_procs(kids, timeout=30)
    assert not alive  # no orphaned worker
    n_after = len(read_manifest(man))
    snapshot = {e["file"]: e["sha256"] for e in read_manifest(man)}
    for f, h in snapshot.items():
        assert sha(out / f) == h  # everything listed is complete
    assert not list(out.glob("*/.*.tmp"))
    time.sleep(1.0)
    assert len(read_manifest(man)) == n_after  # nothing written after the exit
    rep = build_dataset(p, out)
    assert rep.kept >= n_after and rep.kept + rep.written == rep.total == 14
    ref = tmp_path / "ref"
    build_dataset(p, ref, jobs=1)
    assert (ref / "manifest.jsonl").read_bytes() == man.read_bytes()


def test_second_build_on_the_same_folder_is_refused(tmp_path: Path) -> None:
    import fcntl

    out = tmp_path / "ds"
    out.mkdir()
    fd = os.open(out / ".lock", os.O_RDWR | os.O_CREAT)
    fcntl.flock(fd, fcntl.LOCK_EX)  # as a running build holds it
    try:
        with pytest.raises(ValueError, match=r"ds: in use by another faultbed process"):
            build_dataset(suite(tmp_path), out)
    finally:
        os.close(fd)
    assert build_dataset(suite(tmp_path), out).written == 8
