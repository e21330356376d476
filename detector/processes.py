"""Signals and worker processes: a terminated verb stops everything it started.

Design (the same for every verb that starts processes):

- In the parent, SIGTERM (and SIGHUP) raise :class:`Terminated` in the main thread,
  as SIGINT raises ``KeyboardInterrupt``: the stack unwinds through the ``finally``
  blocks, temporary files are removed, journals closed, and ``faultbed`` exits with
  ``128 + signum`` (130 for Ctrl-C, 143 for SIGTERM).
- A signal the process inherited as ignored stays ignored, as the Unix convention
  has it: ``nohup faultbed ...`` survives a hangup, and a background job of a
  non-interactive shell (``faultbed ... &`` in a script), which starts with SIGINT
  ignored, is not stopped by SIGINT (Python then installs no ``KeyboardInterrupt``
  handler either). SIGTERM stops those as any other.
- Workers (:func:`pool_map`) never decide for themselves: they ignore SIGINT (a Ctrl-C
  in a terminal reaches the whole process group; the parent answers it) and take
  SIGTERM's default action, which is to die at once. When the parent is interrupted,
  or a task fails, or a worker dies, the parent terminates every worker (SIGTERM,
  then SIGKILL after a grace period), waits for them to be gone, and only then
  removes their temporary files and returns: nothing is written after it has exited.
- A worker whose parent disappears without cleaning up (``kill -9`` of the parent)
  dies with it: on Linux the kernel sends it SIGKILL (``PR_SET_PDEATHSIG``), and
  everywhere a watchdog thread notices that its parent changed within a fraction of a
  second.

Files are written to a temporary name that carries the writer's process id and
renamed when complete, so a killed writer leaves at most a hidden ``.tmp`` file that
no reader takes for a result; :func:`faultbed.files.remove_stale_temp_files` removes those
whose writer is gone.
"""

from __future__ import annotations

import concurrent.futures as cf
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

T = TypeVar("T")
R = TypeVar("R")

#: Seconds a terminated worker gets to die before it is killed.
GRACE_S = 1.0
_WATCHDOG_PERIOD_S = 0.2


class Terminated(BaseException):
    """Raised in the main thread when the process receives SIGTERM (or SIGHUP).

    A ``BaseException`` like ``KeyboardInterrupt``, so that only ``finally`` blocks and
    cleanup handlers (``except BaseException``) see it.
    """

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def raise_terminated(signum: int, frame: object) -> None:
    """A signal handler that raises :class:`Terminated` (for code that must set it
    again after a library replaced it, such as ``ray.init``)."""
    raise Terminated(signum)


@contextmanager
def terminate_on_signals() -> Iterator[None]:
    """Turn SIGTERM and SIGHUP into :class:`Terminated` for the duration of the block.

    Outside the main thread (handlers can only be set there) this does nothing. The
    previous handlers are restored on exit, so a caller such as a test runner keeps
    its own.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    handler = raise_terminated
    wanted = [signal.SIGTERM] + ([signal.SIGHUP] if hasattr(signal, "SIGHUP") else [])
    # A signal inherited as ignored stays ignored (``nohup`` relies on it for SIGHUP).
    wanted = [s for s in wanted if signal.getsignal(s) is not signal.SIG_IGN]
    previous = {s: signal.signal(s, handler) for s in wanted}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def _die_with_parent(parent_pid: int) -> None:
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass  # the watchdog below still holds

    def watchdog() -> None:
        while os.getppid() == parent_pid:
            time.sleep(_WATCHDOG_PERIOD_S)
        os.kill(os.getpid(), signal.SIGKILL)

    # Also covers a parent that died before prctl took effect.
    threading.Thread(target=watchdog, name="faultbed-watchdog", daemon=True).start()


def worker_init(parent_pid: int) -> None:
    """Initializer of every worker process (see the module notes)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if hasattr(signal, "SIGHUP"):
        signal.signal(signal.SIGHUP, signal.SIG_DFL)
    _die_with_parent(parent_pid)


def _stop(pool: cf.ProcessPoolExecutor) -> list[int]:
    """Terminate every worker of ``pool`` now and wait until they are gone."""
    # Python 3.14 has ProcessPoolExecutor.terminate_workers(); before it the processes
    # are only reachable through this attribute.
    procs = list(getattr(pool, "_processes", {}).values())
    for p in procs:
        if p.is_alive():
            p.terminate()
    deadline = time.monotonic() + GRACE_S
    for p in procs:
        p.join(max(0.0, deadline - time.monotonic()))
        if p.is_alive():
            p.kill()
            p.join()
    pool.shutdown(wait=True, cancel_futures=True)
    return [p.pid for p in procs if p.pid is not None]


class Workers:
    """Worker processes kept for several maps: one start per run, not per stage.

    A spawned worker costs about a second of imports before its first task; a run of
    twenty stages that each started their own pair paid that forty times. The
    processes start at the first :meth:`map` and are reused until :meth:`close`
    (or the end of a ``with`` block). A map that stops early (see :func:`pool_map`)
    stops the workers too; the next map starts new ones. Tasks must not rely on what
    an earlier task left in a worker (the run's jobs are module-level functions of
    their arguments).

    Parameters
    ----------
    jobs : int
        Worker processes.
    context : str, optional
        A multiprocessing start method (``"spawn"``; default the platform's).
    """

    def __init__(self, jobs: int, context: str | None = None) -> None:
        self.jobs, self.context = int(jobs), context
        self._pool: cf.ProcessPoolExecutor | None = None

    def _executor(self) -> cf.ProcessPoolExecutor:
        if self._pool is None:
            import multiprocessing as mp

            self._pool = cf.ProcessPoolExecutor(
                max_workers=self.jobs,
                mp_context=mp.get_context(self.context) if self.context else None,
                initializer=worker_init,
                initargs=(os.getpid(),),
            )
        return self._pool

    def map(
        self,
        fn: Callable[[T], R],
        items: Iterable[T],
        *,
        on_stop: Callable[[list[int]], Any] | None = None,
        ordered: bool = False,
    ) -> Iterator[R]:
        """``fn`` over ``items``; results in completion order (in the order of
        ``items`` with ``ordered``). Stops as :func:`pool_map` does."""
        pool = self._executor()
        try:
            futures = [pool.submit(fn, x) for x in items]
            for fut in futures if ordered else cf.as_completed(futures):
                try:
                    result = fut.result()
                except cf.process.BrokenProcessPool:
                    raise OSError(
                        "a worker process died before finishing its task (killed, or out of memory)"
                    ) from None
                yield result
        except BaseException:
            self._pool = None
            pids = _stop(pool)
            if on_stop is not None:
                on_stop(pids)
            raise

    def close(self) -> None:
        """Let the workers finish and exit (nothing to do if none started)."""
        pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True)

    def __enter__(self) -> Workers:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def pool_map(
    fn: Callable[[T], R],
    items: Iterable[T],
    jobs: int,
    *,
    on_stop: Callable[[list[int]], Any] | None = None,
    ordered: bool = False,
    context: str | None = None,
) -> Iterator[R]:
    """``fn`` over ``items`` in ``jobs`` worker processes; results in completion order
    (in the order of ``items`` with ``ordered``).

    Any exception in the caller (Ctrl-C, :class:`Terminated`, the consumer stopping
    early) or in a task stops every worker at once (see the module notes), then calls
    ``on_stop`` with the workers' process ids (to remove what they left half-written),
    then propagates. A worker that dies by itself is reported as ``OSError``.
    ``context`` names a multiprocessing start method (``"spawn"``; default the
    platform's). One map, one set of workers: :class:`Workers` keeps them for several.
    """
    with Workers(jobs, context) as workers:
        yield from workers.map(fn, items, on_stop=on_stop, ordered=ordered)
