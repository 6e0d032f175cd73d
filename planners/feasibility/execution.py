"""Run a study on a ``concurrent.futures`` executor: retries, time limits, progress, store.

Backends (:func:`make_backend`)

* ``local`` (default): a :class:`~concurrent.futures.ProcessPoolExecutor` of ``workers``
  spawned processes (CasADi objects do not pickle: each worker builds its own model and
  planner objects, cached per scenario and robot; the distance-grid cache on disk is built
  once by the driver before dispatch).
* ``dask``: joins an existing Dask distributed cluster by address (``--scheduler`` or
  ``$DASK_SCHEDULER_ADDRESS``) through :meth:`distributed.Client.get_executor`; optional extra
  ``pip install tacter[dask]``. Workers need tacter installed and the scenario and robot files
  at the same paths (a shared file system).
* ``inline`` (``workers=0``): in this process, one query at a time (debugging, benchmarks).

Time limits: each query runs under a soft deadline of ``QuerySpec.timeout`` seconds (SIGALRM in
a worker's main thread, an asynchronous exception in other threads, e.g. Dask's) and, in a
local worker process, a hard deadline ``HARD_GRACE`` seconds later (``faulthandler`` ends the
process even when native code holds the GIL). The driver also gives up on a query once it is
``2 * HARD_GRACE`` past its deadline. Retries: a query that raises, times out or whose worker
dies is retried ``retries`` times (default once), then recorded with status ``error``,
``timeout`` or ``crashed`` and its reason; the study goes on. When a worker dies with several
queries in flight and none of them is past its deadline, the suspects are retried one at a
time so that only the culprit is charged again.
"""

from __future__ import annotations

import ctypes
import faulthandler
import math
import os
import signal
import sys
import threading
import time
import traceback
from collections import deque
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass

from planners.feasibility.errors import FeasibilityError
from planners.feasibility.query import QueryResult, failed_result, run_query, worker_name
from planners.feasibility.spec import QuerySpec

#: Seconds past the soft deadline after which a local worker process ends itself.
HARD_GRACE = 5.0
#: Driver poll interval, s.
POLL = 0.2
#: Thread-count variables set to 1 for local workers (unless already set).
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


class QueryTimeout(Exception):
    """Raised inside a query that exceeded its wall-clock limit."""


# ---------------------------------------------------------------------------- the task
def _raise_timeout(signum, frame):
    raise QueryTimeout()


def execute_task(query_fn, q: QuerySpec, hard_exit: bool) -> dict:
    """Run ``query_fn(q)`` under its time limits in a worker; never raises (but may be ended).

    Returns a dict: ``status`` ('ok', 'error', 'timeout'), ``result`` (QueryResult dict) or
    ``reason``, ``wall`` (s), ``worker`` (host:pid).
    """
    t0 = time.perf_counter()
    timeout = float(q.timeout)
    main = threading.current_thread() is threading.main_thread()
    lock = threading.Lock()
    state = {"done": False, "fired": False}
    timer = None
    old = None
    if main and hasattr(signal, "setitimer"):
        old = signal.signal(signal.SIGALRM, _raise_timeout)
        signal.setitimer(signal.ITIMER_REAL, timeout)
    else:
        tid = threading.get_ident()

        def fire():
            with lock:
                if not state["done"]:
                    state["fired"] = True
                    ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(tid),
                                                               ctypes.py_object(QueryTimeout))

        timer = threading.Timer(timeout, fire)
        timer.daemon = True
        timer.start()
    if hard_exit:
        faulthandler.dump_traceback_later(timeout + HARD_GRACE, exit=True)
    out: dict
    try:
        try:
            r = query_fn(q)
            if not isinstance(r, QueryResult):
                raise TypeError(f"the query function returned {type(r).__name__}, not "
                                "QueryResult")
            out = {"status": "ok", "result": r.to_dict()}
        finally:
            if old is not None:
                signal.setitimer(signal.ITIMER_REAL, 0)
            with lock:
                state["done"] = True
            if timer is not None:
                timer.cancel()
    except QueryTimeout:
        out = {"status": "timeout", "reason": f"query exceeded its time limit of {timeout:g} s"}
    except Exception as exc:  # noqa: BLE001 - every failure is recorded, the study goes on
        tb = traceback.extract_tb(exc.__traceback__)
        where = f" (at {Path_name(tb[-1].filename)}:{tb[-1].lineno} in {tb[-1].name})" \
            if tb else ""
        out = {"status": "error", "reason": f"{type(exc).__name__}: {exc}{where}"}
    finally:
        if hard_exit:
            faulthandler.cancel_dump_traceback_later()
        if old is not None:
            signal.signal(signal.SIGALRM, old)
    if state["fired"] and timer is not None:
        # an asynchronous exception that was not delivered yet must not leak out
        ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(threading.get_ident()),
                                                   ctypes.c_void_p(0))
    out["wall"] = time.perf_counter() - t0
    out["worker"] = worker_name()
    return out


def Path_name(filename: str) -> str:
    parts = filename.replace("\\", "/").split("/")
    return "/".join(parts[-2:])


#: prctl option: deliver a signal to this process when its parent dies (linux/prctl.h).
_PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int) -> bool:
    """Make the kernel SIGKILL this process when its parent dies (Linux ``PR_SET_PDEATHSIG``).

    A study driver killed with SIGKILL runs no clean-up, so without this its pool workers
    live on (an orphaned worker may run a query for minutes). If the parent is already gone
    (it died before the call), exit at once. Returns False where prctl is not available.

    The signal fires when the *thread* that started the worker ends: the pool must be created
    and restarted by the thread that owns it for its lifetime (the study driver's).
    """
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0:
            return False
    except (OSError, AttributeError):
        return False
    if os.getppid() != parent_pid:       # the parent died before prctl took effect
        os._exit(1)
    return True


def _init_worker(parent_pid: int | None = None) -> None:
    """Local worker start-up: die with the driver, cheap-to-share imports, quiet logs."""
    if parent_pid is not None:
        die_with_parent(parent_pid)
    os.environ.setdefault("MPLBACKEND", "Agg")
    import numpy  # noqa: F401

    import planners.problem  # noqa: F401


# ---------------------------------------------------------------------------- backends
class Backend:
    """An executor plus what the driver needs to know about it."""

    kind = "executor"
    hard_exit = False

    def __init__(self, executor, slots: int):
        self.executor = executor
        self.slots = max(1, int(slots))

    def submit(self, fn, *args) -> Future:
        return self.executor.submit(fn, *args)

    def restart(self) -> None:
        raise FeasibilityError("the executor broke and cannot be restarted")

    def abandon(self, future: Future) -> None:
        future.cancel()

    def describe(self) -> str:
        return f"{self.kind} ({self.slots} slot{'s' if self.slots != 1 else ''})"

    def close(self) -> None:
        self.executor.shutdown(wait=False, cancel_futures=True)


class InlineExecutor:
    """A ``concurrent.futures``-style executor that runs each call at submit (this process)."""

    def submit(self, fn, *args, **kwargs) -> Future:
        f: Future = Future()
        f.set_running_or_notify_cancel()
        try:
            f.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # noqa: BLE001
            f.set_exception(exc)
        return f

    def shutdown(self, wait: bool = True, cancel_futures: bool = False) -> None:
        pass


class InlineBackend(Backend):
    kind = "inline"

    def __init__(self):
        super().__init__(InlineExecutor(), 1)


class LocalBackend(Backend):
    """Process pool of spawned workers; restarted when a worker dies or hangs."""

    kind = "local"
    hard_exit = True

    def __init__(self, workers: int):
        self.workers = int(workers)
        super().__init__(self._new(), workers)

    def _new(self):
        import multiprocessing as mp

        # one BLAS/OpenMP thread per worker: the workers already fill the cores
        for var in _THREAD_VARS:
            os.environ.setdefault(var, "1")
        return ProcessPoolExecutor(self.workers, mp_context=mp.get_context("spawn"),
                                   initializer=_init_worker, initargs=(os.getpid(),))

    def restart(self) -> None:
        self._kill()
        self.executor = self._new()

    def _kill(self) -> None:
        procs = list((getattr(self.executor, "_processes", None) or {}).values())
        for p in procs:
            try:
                p.kill()
            except Exception:  # noqa: BLE001 - already gone
                pass
        self.executor.shutdown(wait=False, cancel_futures=True)
        for p in procs:
            p.join(timeout=5)

    def abandon(self, future: Future) -> None:
        # the worker is stuck past its hard deadline: end the pool, start another
        self.restart()

    def close(self) -> None:
        self.executor.shutdown(wait=True, cancel_futures=True)


class DaskBackend(Backend):
    """A Dask distributed cluster joined by address (the client's concurrent executor)."""

    kind = "dask"

    def __init__(self, address: str):
        try:
            from distributed import Client
        except ImportError as exc:
            raise FeasibilityError("--scheduler needs Dask distributed: pip install "
                                   "'tacter[dask]'") from exc
        try:
            self.client = Client(address, timeout=30, set_as_default=False)
        except OSError as exc:
            raise FeasibilityError(f"cannot reach the Dask scheduler at {address}: {exc}; "
                                   "check the address (tcp://HOST:PORT) and that the "
                                   "scheduler runs") from exc
        self.address = address
        slots = sum(self.client.nthreads().values())
        if slots < 1:
            self.client.wait_for_workers(1, timeout=60)
            slots = sum(self.client.nthreads().values())
        super().__init__(self.client.get_executor(pure=False), slots)

    def describe(self) -> str:
        return f"dask {self.address} ({self.slots} threads)"

    def close(self) -> None:
        try:
            self.executor.shutdown(wait=False)
        finally:
            self.client.close()


def make_backend(workers: int | None = None, scheduler: str | None = None) -> Backend:
    """The backend for ``--workers`` / ``--scheduler`` (or ``$DASK_SCHEDULER_ADDRESS``).

    ``workers`` None: one process per CPU; 0: inline in this process.
    """
    address = scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS")
    if address:
        return DaskBackend(address)
    if workers is None:
        workers = os.cpu_count() or 1
    if workers < 0:
        raise FeasibilityError(f"--workers must be >= 0, got {workers}")
    if workers == 0:
        return InlineBackend()
    return LocalBackend(workers)


# ---------------------------------------------------------------------------- progress
class Progress:
    """One stderr line: done/total, failures, rate and ETA (``\\r``-updated on a terminal,
    otherwise printed at most every ``every`` s)."""

    def __init__(self, total: int, skipped: int = 0, stream=None, every: float = 10.0,
                 enabled: bool = True):
        self.total, self.skipped = total, skipped
        self.stream = stream or sys.stderr
        self.enabled = enabled and total > 0
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.every = every
        self.t0 = time.perf_counter()
        self.last = -math.inf
        self.done = 0
        self.failed = 0

    @staticmethod
    def _hms(s: float) -> str:
        if not math.isfinite(s):
            return "--:--"
        s = int(round(s))
        return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}" if s >= 3600 else \
            f"{s // 60}:{s % 60:02d}"

    def line(self) -> str:
        el = time.perf_counter() - self.t0
        rate = self.done / el * 60 if el > 0 else 0.0
        left = self.total - self.done
        eta = el / self.done * left if self.done else math.nan
        pct = 100.0 * self.done / self.total if self.total else 100.0
        skip = f", {self.skipped} already done" if self.skipped else ""
        return (f"feasibility: {self.done}/{self.total} ({pct:.0f}%{skip}), {self.failed} failed"
                f", {rate:.1f} queries/min, elapsed {self._hms(el)}, ETA {self._hms(eta)}")

    def update(self, done: int, failed: int, force: bool = False) -> None:
        self.done, self.failed = done, failed
        if not self.enabled:
            return
        now = time.perf_counter()
        if self.tty:
            self.stream.write("\r" + self.line() + "\x1b[K")
            self.stream.flush()
        elif force or now - self.last >= self.every:
            self.stream.write(self.line() + "\n")
            self.stream.flush()
            self.last = now

    def finish(self) -> None:
        if not self.enabled:
            return
        if self.tty:
            self.stream.write("\r" + self.line() + "\x1b[K\n")
        else:
            self.stream.write(self.line() + "\n")
        self.stream.flush()


# ------------------------------------------------------------------------------ driver
@dataclass(frozen=True)
class StudySummary:
    """What a run did. total = queries in the study; skipped = finished before this run;
    ran = recorded by this run; planned / failed (status != ok) among them; retried = failed
    attempts that were retried; elapsed_s; run_id; store (path)."""

    total: int
    skipped: int
    ran: int
    planned: int
    failed: int
    retried: int
    elapsed_s: float
    run_id: int
    store: str
    executor: str


@dataclass
class _Slot:
    q: QuerySpec
    attempt: int
    t0: float
    isolated: bool


def run_queries(queries: list[QuerySpec], store, backend: Backend, *, query_fn=run_query,
                retries: int = 1, retry_failed: bool = False, progress: bool = True,
                spec: dict | None = None, stop_after: int | None = None,
                on_result=None) -> StudySummary:
    """Run the unfinished ``queries`` on ``backend`` and append their results to ``store``.

    Parameters
    ----------
    queries : list of QuerySpec;  store : ResultStore;  backend : Backend
    query_fn : picklable callable(QuerySpec) -> QueryResult (default :func:`run_query`).
    retries : int — extra attempts after an error, timeout or crash.
    retry_failed : bool — also rerun queries whose latest record is a failure.
    stop_after : int or None — stop dispatching after this many results (tests).
    on_result : callable(QueryResult) or None.
    """
    t_start = time.perf_counter()
    if retries < 0:
        raise FeasibilityError(f"retries must be >= 0, got {retries}")
    finished = store.finished(retry_failed=retry_failed)
    todo = [q for q in queries if q.query_id not in finished]
    skipped = len(queries) - len(todo)
    run_id = store.begin_run(spec or {}, queries, backend.describe())
    bar = Progress(len(queries), skipped, enabled=progress)
    pending: deque = deque((q, 1, False) for q in todo)
    inflight: dict[Future, _Slot] = {}
    ran = planned = failed = retried = 0

    def record(r: QueryResult) -> None:
        nonlocal ran, planned, failed
        store.append(r, run_id)
        ran += 1
        planned += int(r.planned)
        failed += int(not r.ok)
        if on_result is not None:
            on_result(r)
        bar.update(skipped + ran, failed)

    def fail(slot: _Slot, kind: str, reason: str, wall: float, worker: str = "") -> None:
        nonlocal retried
        q = slot.q
        if slot.attempt <= retries:
            store.log_attempt(q.query_id, run_id, slot.attempt, kind, reason, worker)
            retried += 1
            pending.appendleft((q, slot.attempt + 1, kind == "crashed"))
        else:
            record(failed_result(q, kind, reason, slot.attempt, wall, worker))

    def submit(q, attempt, isolated):
        f = backend.submit(execute_task, query_fn, q, backend.hard_exit)
        inflight[f] = _Slot(q, attempt, time.perf_counter(), isolated)

    bar.update(skipped, 0, force=True)
    try:
        while pending or inflight:
            if stop_after is not None and ran >= stop_after:
                break
            # dispatch: an isolated (crash suspect) query runs alone
            while pending and len(inflight) < backend.slots:
                if any(s.isolated for s in inflight.values()):
                    break
                if pending[0][2] and inflight:
                    break
                q, attempt, isolated = pending.popleft()
                submit(q, attempt, isolated)
            done, _ = wait(list(inflight), timeout=POLL, return_when=FIRST_COMPLETED)
            broken = False
            for f in done:
                slot = inflight.pop(f)
                wall = time.perf_counter() - slot.t0
                try:
                    out = f.result()
                except BrokenProcessPool:
                    broken = True
                    inflight[f] = slot          # handled below with the others
                    continue
                except Exception as exc:  # noqa: BLE001 - dask KilledWorker, cancelled, ...
                    fail(slot, "crashed", f"worker lost: {type(exc).__name__}: {exc}", wall)
                    continue
                if out["status"] == "ok":
                    from planners.feasibility.query import with_execution

                    r = QueryResult.from_dict(out["result"])
                    record(with_execution(r, slot.attempt, out["wall"]))
                else:
                    fail(slot, out["status"], out["reason"], out["wall"], out["worker"])
            if broken:
                _handle_broken_pool(inflight, backend, fail, pending)
                continue
            # driver-side deadline (a worker that could not end itself)
            now = time.perf_counter()
            for f, slot in list(inflight.items()):
                if now - slot.t0 > slot.q.timeout + 2 * HARD_GRACE and not f.done():
                    inflight.pop(f)
                    others = list(inflight.items())
                    backend.abandon(f)
                    fail(slot, "timeout", f"query exceeded its time limit of "
                         f"{slot.q.timeout:g} s and did not stop; its worker was abandoned",
                         now - slot.t0)
                    if backend.kind == "local":
                        # the pool was restarted: resubmit the others (not charged)
                        for f2, s2 in others:
                            inflight.pop(f2, None)
                            pending.appendleft((s2.q, s2.attempt, s2.isolated))
    finally:
        bar.finish()
        for f in list(inflight):
            f.cancel()
    return StudySummary(len(queries), skipped, ran, planned, failed, retried,
                        time.perf_counter() - t_start, run_id, str(store.path),
                        backend.describe())


def _handle_broken_pool(inflight: dict, backend: Backend, fail, pending) -> None:
    """A local worker died: charge the query past its deadline (hung), or every in-flight
    query (isolated retries) when none is; restart the pool; resubmit the innocent."""
    now = time.perf_counter()
    slots = list(inflight.values())
    inflight.clear()
    backend.restart()
    overdue = [s for s in slots if now - s.t0 >= s.q.timeout]
    if overdue:
        for s in slots:
            if s in overdue:
                fail(s, "timeout", f"query exceeded its time limit of {s.q.timeout:g} s (worker "
                     "ended after the hard deadline)", now - s.t0)
            else:
                pending.appendleft((s.q, s.attempt, s.isolated))
        return
    reason = "the worker process died (crash, out of memory or killed)"
    if len(slots) > 1:
        reason += f" with {len(slots)} queries in flight"
    for s in slots:
        fail(s, "crashed", reason, now - s.t0)
