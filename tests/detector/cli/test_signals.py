"""Signals to ``faultbed generate --jobs 2``: every worker stops with the parent, nothing
half-written is left, nothing is written after it has exited."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest
from faultbed.scenarios.recording import Recording

from faultbed.files import remove_stale_temp_files, temp_name_prefix
from tests.cli_helpers import sigint_at_default

# Long enough that a worker is always mid-mission when the signal comes (about 0.5 s
# each), short enough for CI; many seeds so the plan is never done before the signal.
GENERATE = ["generate", "-s", "nominal", "--seed", "0", "--duration", "60", "--count", "40"]


def start(out: Path, *extra: str, jobs: int = 2, ignored: tuple[int, ...] = ()) -> subprocess.Popen:
    """``generate`` in its own process group, SIGINT at its default disposition
    unless listed in ``ignored`` (inherited as ignored, as ``nohup`` or ``cmd &`` do)."""

    def dispositions() -> None:
        sigint_at_default()
        for s in ignored:
            signal.signal(s, signal.SIG_IGN)

    cmd = [sys.executable, "-c", "from faultbed.detector.cli import main; main()", *GENERATE]
    return subprocess.Popen(
        [*cmd, "--jobs", str(jobs), "-q", "--out", str(out), *extra],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group, as a shell job would be
        preexec_fn=dispositions,
    )


def wait_until(pred, proc: subprocess.Popen, timeout: float = 120.0) -> None:
    t0 = time.monotonic()
    while not pred():
        if proc.poll() is not None:
            raise AssertionError(f"generate ended (rc {proc.returncode}) before the signal")
        if time.monotonic() - t0 > timeout:
            raise AssertionError("timed out waiting for generate")
        time.sleep(0.02)


def running_workers(proc: subprocess.Popen, out: Path) -> list[psutil.Process]:
    """Start-up is over once both workers exist and one recording is complete."""
    parent = psutil.Process(proc.pid)
    wait_until(lambda: len(parent.children()) >= 2 and any(out.glob("*.parquet")), proc)
    return parent.children()


def listing(out: Path) -> dict[str, tuple[int, int]]:
    return {p.name: (p.stat().st_size, p.stat().st_mtime_ns) for p in out.iterdir()}


def assert_all_gone(workers: list[psutil.Process], timeout: float = 5.0) -> None:
    _, alive = psutil.wait_procs(workers, timeout=timeout)
    assert not alive, f"workers survived the parent: {[p.pid for p in alive]}"


def assert_clean_and_quiet(out: Path) -> None:
    """No temporary file, every recording complete, and nothing changes afterwards."""
    before = listing(out)
    assert before and not [n for n in before if n.startswith(".")], sorted(before)
    for name in before:
        assert Recording.read(out / name).n_samples == 3000  # complete, readable
    time.sleep(1.0)  # a surviving writer would show here
    assert listing(out) == before


@pytest.mark.parametrize(
    ("signum", "rc"), [(signal.SIGTERM, 128 + signal.SIGTERM), (signal.SIGINT, 130)]
)
def test_signal_to_the_parent_stops_every_worker(tmp_path, signum, rc) -> None:
    out = tmp_path / "out"
    proc = start(out)
    workers = running_workers(proc, out)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == rc, err
    # one line (click puts a newline after the ^C echo first)
    assert err.strip().count("\n") == 0 and ("terminated" in err or "aborted" in err), err
    # the parent waited for its workers: they are gone already, not soon
    assert not [p.pid for p in workers if psutil.pid_exists(p.pid)]
    assert_clean_and_quiet(out)


def test_ctrl_c_to_the_whole_group_and_sigterm_to_a_serial_run(tmp_path) -> None:
    # A terminal's Ctrl-C reaches every process of the job: the workers leave it to
    # the parent, which stops them at once.
    out = tmp_path / "group"
    proc = start(out)
    workers = running_workers(proc, out)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130 and "aborted" in err, err
    assert_all_gone(workers, timeout=0.5)
    assert_clean_and_quiet(out)
    # --jobs 1: the mission in progress unwinds through the recording writer
    out = tmp_path / "serial"
    proc = start(out, jobs=1)
    wait_until(lambda: any(out.glob("*.parquet")), proc)
    time.sleep(0.3)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert_clean_and_quiet(out)


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_signal_inherited_as_ignored_stays_ignored(tmp_path, jobs) -> None:
    """``cmd &`` in a script ignores SIGINT, ``nohup`` ignores SIGHUP: faultbed keeps
    both ignored (it runs on), and SIGTERM still stops it cleanly."""
    out = tmp_path / "out"
    proc = start(out, jobs=jobs, ignored=(signal.SIGINT, signal.SIGHUP))
    if jobs == 2:
        workers = running_workers(proc, out)
    else:
        wait_until(lambda: any(out.glob("*.parquet")), proc)
    os.killpg(proc.pid, signal.SIGINT)
    proc.send_signal(signal.SIGHUP)
    time.sleep(1.0)
    assert proc.poll() is None, proc.stderr.read()
    if jobs == 2:
        assert all(p.is_running() for p in workers)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert_clean_and_quiet(out)


def test_sigkill_of_the_parent_takes_the_workers_with_it(tmp_path) -> None:
    out = tmp_path / "out"
    proc = start(out)
    workers = running_workers(proc, out)
    proc.kill()
    proc.wait()
    assert_all_gone(workers)
    # no cleanup could run: at most a hidden temp file per worker, never a torn result
    names = listing(out)
    temps = [n for n in names if n.startswith(".")]
    assert len(temps) <= 2 and all(n.endswith(".tmp") for n in temps)
    for name in set(names) - set(temps):
        assert Recording.read(out / name).n_samples == 3000
    time.sleep(1.0)
    assert listing(out) == names
    # the next generate into the folder removes them (their writers are dead)
    done = [n for n in names if not n.startswith(".")]
    targets = [f"nominal_seed{s}.parquet" for s in range(40)]
    assert sorted(p.name for p in remove_stale_temp_files(out, targets)) == sorted(temps)
    assert sorted(listing(out)) == sorted(done)


def test_a_worker_killed_stops_the_run_with_one_line(tmp_path) -> None:
    out = tmp_path / "out"
    proc = start(out)
    workers = running_workers(proc, out)
    workers[0].send_signal(signal.SIGKILL)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 2 and err.count("\n") == 1, err
    assert "worker process died" in err
    assert_all_gone(workers, timeout=0.5)
    assert_clean_and_quiet(out)


def test_stale_temp_files_of_live_writers_are_kept(tmp_path) -> None:
    target = tmp_path / "a.parquet"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)  # fmt: skip
    mine = tmp_path / (temp_name_prefix(target) + "x1.tmp")
    gone = tmp_path / (temp_name_prefix(target, int(dead.stdout)) + "x2.tmp")
    other = tmp_path / (temp_name_prefix(tmp_path / "b.parquet", int(dead.stdout)) + "x3.tmp")
    for p in (mine, gone, other):
        p.write_bytes(b"partial")
    assert remove_stale_temp_files(tmp_path, ["a.parquet"]) == [gone]
    assert mine.exists() and other.exists()  # a live writer's, and not one of ours
    # with explicit pids (writers the caller has stopped) only theirs go
    assert remove_stale_temp_files(tmp_path, ["a.parquet"], pids=[os.getpid()]) == [mine]


def test_a_bench_child_dies_with_a_killed_bench(tmp_path) -> None:
    code = (
        "from faultbed.detector.bench.tools import run_child; "
        "run_child('import time; time.sleep(60)')"
    )
    proc = subprocess.Popen([sys.executable, "-c", code])
    parent = psutil.Process(proc.pid)
    wait_until(lambda: bool(parent.children()), proc)
    children = parent.children()
    proc.kill()
    proc.wait()
    assert_all_gone(children)


def _square_or_fail(x: int) -> int:
    if x == 13:
        raise ValueError("thirteen is refused")
    return x * x


@pytest.mark.parametrize("context", [None, "spawn"])
def test_pool_map_orders_results_and_a_failed_task_stops_the_rest(context) -> None:
    from faultbed.detector.processes import pool_map

    got = list(pool_map(_square_or_fail, range(6), 2, ordered=True, context=context))
    assert got == [0, 1, 4, 9, 16, 25]
    assert sorted(pool_map(_square_or_fail, range(6), 2, context=context)) == got
    stopped: list[list[int]] = []
    with pytest.raises(ValueError, match="thirteen is refused"):
        list(pool_map(_square_or_fail, range(40), 2, on_stop=stopped.append, context=context))
    (pids,) = stopped
    assert len(pids) == 2 and not any(psutil.pid_exists(p) for p in pids)


def _pid(_x: int) -> int:
    return os.getpid()


def test_workers_serve_several_maps_and_a_failed_one_starts_afresh() -> None:
    """The run's stages share their workers (no second start), a failed map stops them
    as pool_map does, and the next map gets new ones; close() lets them exit."""
    from faultbed.detector.processes import Workers

    with Workers(2, context="spawn") as w:
        first = set(w.map(_pid, range(8)))
        second = set(w.map(_pid, range(8)))
        assert second <= first and os.getpid() not in first
        stopped: list[list[int]] = []
        with pytest.raises(ValueError, match="thirteen is refused"):
            list(w.map(_square_or_fail, range(40), on_stop=stopped.append))
        (pids,) = stopped
        assert set(pids) >= first and not any(psutil.pid_exists(p) for p in pids)
        assert list(w.map(_square_or_fail, range(4), ordered=True)) == [0, 1, 4, 9]
        third = set(w.map(_pid, range(8)))
        assert not third & first
    assert third and not any(psutil.pid_exists(p) for p in third)


def test_a_signal_a_library_turned_into_its_own_error_still_decides(capsys) -> None:
    """dm_control's MJCF parser catches everything and raises its own error: SIGTERM
    arriving while it parses must still end the run as terminated, not as an error."""
    from faultbed.detector.cli import _exit_on
    from faultbed.detector.processes import Terminated

    def wrapped(inner: BaseException) -> BaseException:
        try:
            try:
                raise inner
            except BaseException:
                raise ValueError("Line 88: error while parsing element <framequat>: 15")  # noqa: B904 (the library chains implicitly)
        except ValueError as exc:
            return exc

    for inner, code, words in (
        (Terminated(signal.SIGTERM), 128 + signal.SIGTERM, "terminated (SIGTERM)"),
        (KeyboardInterrupt(), 130, "aborted"),
    ):
        with pytest.raises(SystemExit) as ex:
            _exit_on(wrapped(inner))
        assert ex.value.code == code and words in capsys.readouterr().err
    with pytest.raises(SystemExit) as ex:  # a plain error stays an error
        _exit_on(ValueError("x.toml: bad"))
    assert ex.value.code == 2 and "faultbed: error: x.toml: bad" in capsys.readouterr().err
    with pytest.raises(RuntimeError):  # a bug keeps its traceback
        _exit_on(RuntimeError("bug"))
