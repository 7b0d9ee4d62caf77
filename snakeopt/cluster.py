"""Running a sweep's cases on Dask, each row written to a CSV table as its case finishes.

:func:`run_cases` submits cases to a ``dask.distributed`` cluster, a :class:`~distributed.LocalCluster`
of ``workers`` processes on the loopback address by default, or an existing cluster at
``scheduler`` (``tcp://host:port``; its workers need snakeopt installed, the cases carry their
problem text, so no shared file system is needed). At most a few cases per worker thread are in
flight (two per thread), so while it runs a sweep of millions of cases holds only their keys in memory (the report at
its end reads the table back, about 1.5 KB per row), and every finished row is
appended to :class:`ResultsTable` (one ``write`` and ``flush`` per row) before the next case is
submitted. A case whose worker dies (killed, out of memory) becomes a row with that message; the
sweep goes on. A Ctrl-C stops it within a poll (50 ms): the rows written stay, and running the
sweep again resumes (cases whose key is in the table are skipped).
"""

from __future__ import annotations

import csv
import itertools
import logging
import math
import os
import time

from . import interrupt
from .errors import PlanningError, ProblemError

__all__ = ["ResultsTable", "run_cases", "local_cluster"]

#: Dask settings for the local workers. Dask starts them with ``MALLOC_TRIM_THRESHOLD_=65536`` (glibc
#: returns freed memory at once): a case, which allocates and frees many small arrays, then runs
#: 12-15 % slower (measured: s_bend, 20 steps, 0.83 s in a plain process, 0.92-0.99 s with it);
#: the BLAS thread counts stay at one per worker, and the statistical profiler (a sample of every
#: task's stack every 10 ms) is off; a case whose worker dies is tried once more on another (Dask's
#: default tries it four times, restarting a worker each time).
WORKER_CONFIG = {"distributed.nanny.pre-spawn-environ": {"OMP_NUM_THREADS": 1, "MKL_NUM_THREADS": 1,
                                                         "OPENBLAS_NUM_THREADS": 1},
                 "distributed.worker.profile.enabled": False,
                 "distributed.worker.preload": ["snakeopt.cluster"],  # dask_setup below
                 # a case on a worker that dies errs at once (Dask never reruns it beside other cases);
                 # run_cases sends it again, alone on a worker, up to CASE_RETRIES times
                 "distributed.scheduler.allowed-failures": 0}

#: Times a case whose worker died is submitted again before it becomes a row. Dask counts a death
#: against every case on the dying worker (the one running and the one waiting), so the innocent
#: case beside a killer errs too; sent again *alone* on a worker it runs, while a killer dies every
#: time and is a row after CASE_RETRIES + 1 deaths, taking no other case with it.
CASE_RETRIES = 2

#: Seconds a sweep waits with cases to run and no worker in the cluster before it stops (one line,
#: exit 3; the rows written so far stay and the next run resumes): the workers of a local cluster
#: died and were not restarted, or an existing scheduler has none.
NO_WORKERS_SECONDS = 60.0

#: What is said when dask.distributed is not installed.
NO_DASK = ("snakeopt sweep needs dask.distributed: pip install '.[sweep]' in the checkout (or 'dask[distributed]'), "
           "or run the cases in this process with --workers 0")

#: How long to wait for an existing scheduler (``--scheduler``) to answer.
CONNECT_TIMEOUT = "10s"

#: The largest sweep table read back (a million cases make about 700 MB).
MAX_TABLE_BYTES = 4 * 1024**3

#: Columns read back as text, never as numbers: a key such as ``2006266227422180`` or ``12e4...``
#: (about 1 in 700 keys) is not a number, nor is a problem named ``1`` or ``nan``.
TEXT_COLUMNS = frozenset({"key", "problem", "modes", "solver", "fit", "stage", "message", "checked"} |
                         {f"collision_frames_{m}" for m in ("linear", "iterated", "nonlinear", "constrained")})

#: Cases in flight per worker thread: the one running and one waiting, so a worker never waits for
#: the client (which polls every 50 ms). One in flight was
#: measured too: 1.63x instead of 1.72x on bench --sweep's independent cases.
IN_FLIGHT_PER_THREAD = 2
#: Cases read ahead of the submitted ones, from which each worker picks its own groups' cases.
LOOKAHEAD = 256


class ResultsTable:
    """A CSV table of rows with fixed ``columns``, appended one row at a time.

    Parameters
    ----------
    path : str
        The CSV file; created with its header when missing. A last line cut off by a killed run
        (no newline) is removed when the table is opened.
    columns : tuple of str
        The header; an existing file with another header is refused (it is another kind of table).
    """

    def __init__(self, path, columns):
        self.path = os.fspath(path)
        self.columns = tuple(columns)
        self._fh = None

    def open(self):
        """Open for appending (writing the header of a new file); returns the keys already there."""
        keys = set()
        if os.path.lexists(self.path):
            if os.path.islink(self.path) or not os.path.isfile(self.path):
                raise ProblemError("expected a regular file for the results table, found a device, FIFO, "
                                   "folder or link", path=self.path)
            size = os.path.getsize(self.path)
            if size > MAX_TABLE_BYTES:
                raise ProblemError(f"expected a results table of at most {MAX_TABLE_BYTES} bytes, found {size}",
                                   path=self.path)
            with open(self.path, "rb+") as fh:  # a row cut off by a killed run: back to the last newline
                end = size  # read backwards in blocks: a table of gigabytes is not read into memory
                while end > 0:
                    start = max(0, end - 65536)
                    fh.seek(start)
                    i = fh.read(end - start).rfind(b"\n")
                    if i >= 0:
                        end = start + i + 1
                        break
                    end = start
                if end != size:
                    fh.truncate(end)
            try:
                with open(self.path, encoding="utf-8", errors="strict", newline="") as fh:
                    reader = csv.reader(fh)
                    header = next(reader, None)
                    if header is not None and tuple(header) != self.columns:
                        raise ProblemError(f"expected a results table with the columns {', '.join(self.columns[:4])}, ..., "
                                           f"found other columns ({', '.join(header[:4])}, ...): another kind of table "
                                           "or another snakeopt version; choose another --out", path=self.path)
                    for r in reader:
                        if r and len(r) != len(self.columns):
                            raise ProblemError(f"line {reader.line_num}: expected a row of {len(self.columns)} fields, "
                                               f"found {len(r)} (a damaged table); remove the line or choose another --out",
                                               path=self.path)
                        if r:
                            keys.add(r[0])
            except (UnicodeDecodeError, csv.Error) as exc:
                raise ProblemError(f"not a CSV table ({type(exc).__name__}: {exc})", path=self.path) from None
            if header is None:
                os.unlink(self.path)
        new = not os.path.exists(self.path)
        self._fh = open(self.path, "a", encoding="utf-8", newline="")
        self._writer = csv.writer(self._fh, lineterminator="\n")
        if new:
            self._writer.writerow(self.columns)
            self._fh.flush()
        return keys

    def append(self, row: dict):
        """Write one row (missing columns empty) and flush it to the file."""
        self._writer.writerow([_cell(row.get(c)) for c in self.columns])
        self._fh.flush()

    def close(self):
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    @staticmethod
    def read(path, headers=None):
        """The rows of a table as dicts of typed values (numbers, booleans, None for empty cells).

        ``headers``: the column tuples accepted (default any). Raises ProblemError for a file that
        is not a regular file, larger than :data:`MAX_TABLE_BYTES`, or has another header.
        """
        p = os.fspath(path)
        if not os.path.isfile(p):
            raise ProblemError("expected a sweep table (a results.csv file), found no such regular file", path=p)
        if os.path.getsize(p) > MAX_TABLE_BYTES:
            raise ProblemError(f"expected a sweep table of at most {MAX_TABLE_BYTES} bytes, found "
                               f"{os.path.getsize(p)}", path=p)
        try:
            with open(p, encoding="utf-8", newline="") as fh:
                reader = csv.DictReader(fh)
                if headers is not None and tuple(reader.fieldnames or ()) not in tuple(map(tuple, headers)):
                    raise ProblemError("expected the header of a snakeopt sweep table (key, problem, ...), found "
                                       f"{', '.join((reader.fieldnames or ['nothing'])[:3])}", path=p)
                rows = []
                for r in reader:
                    if None in r or None in r.values():  # a row longer or shorter than the header
                        raise ProblemError(f"line {reader.line_num}: expected a row of {len(reader.fieldnames)} "
                                           "fields (a damaged table)", path=p)
                    if r.get("key"):
                        rows.append({k: v if k in TEXT_COLUMNS and v != "" else _typed(v) for k, v in r.items()})
                return rows
        except (UnicodeDecodeError, csv.Error) as exc:
            raise ProblemError(f"not a CSV table ({type(exc).__name__}: {exc})", path=p) from None


def _cell(v):
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("inf" if v > 0 else "-inf" if v < 0 else "nan")
    return v


def _typed(v):
    if v is None or v == "":
        return None
    if v in ("true", "false"):
        return v == "true"
    try:
        return int(v)
    except ValueError:
        pass
    try:
        return float(v)
    except ValueError:
        return v


def dask_setup(worker):
    """Run by every local worker process as it starts (a Dask preload): ignore SIGINT.

    A Ctrl-C on a terminal reaches the whole process group, the workers too; the sweep's own
    process stops them (and writes what it has), so a worker must neither die with a traceback
    nor stop a case half-way on its own. A worker restarted later (after a case killed its
    process) runs this again.
    """
    import signal
    import threading

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def local_cluster(workers):
    """A LocalCluster of ``workers`` single-threaded processes on 127.0.0.1, quiet; its HTTP server
    (health and metrics, the dashboard where bokeh is installed) on a free loopback port, never on
    another interface or the fixed port 8787."""
    import dask
    from dask.distributed import LocalCluster

    with dask.config.set(WORKER_CONFIG):  # the workers' processes are given the config of this moment
        return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                            dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR)


def connect(scheduler):
    """A ``dask.distributed`` Client of the scheduler at ``scheduler`` (``tcp://host:port``), or a
    one-line ProblemError naming ``--scheduler`` (waits at most :data:`CONNECT_TIMEOUT`)."""
    try:
        from dask.distributed import Client
    except ImportError:
        raise ProblemError(NO_DASK) from None
    try:
        return Client(scheduler, timeout=CONNECT_TIMEOUT)
    except Exception as exc:  # OSError, TimeoutError, ValueError; TypeError for tls:// without TLS, ucx://
        message = f"cannot connect to the Dask scheduler ({type(exc).__name__}: {exc})"
    # the half-made Client is collected here and now: collected later, inside the start of another
    # cluster's event loop, its __del__ (which stops its own loop) deadlocked a test run
    import gc

    gc.collect()
    raise ProblemError(message, key="--scheduler")


def run_cases(cases, func, sink, blank, *, workers=None, scheduler=None, skip=(), progress=None):
    """Run ``func(case)`` for every case not in ``skip`` on Dask; ``sink(row)`` as each finishes.

    Parameters
    ----------
    cases : iterable of Case
        Consumed lazily.
    func : callable
        ``func(case) -> dict``, importable by the workers (``snakeopt.study.run_case``).
    sink : callable
        Called with every row, in the order the cases finish.
    blank : callable
        ``blank(case) -> dict``: the row of a case whose worker failed (its message is filled in).
    workers : int, optional
        Processes of the local cluster (default: the CPU count). ``0`` runs the cases in this
        process, one after the other, without Dask.
    scheduler : str, optional
        The address of an existing ``dask.distributed`` scheduler; ``workers`` is then ignored.
    skip : set of str
        Case keys already done (their rows are in the table).
    progress : callable, optional
        ``progress(row)`` after every row.

    Returns
    -------
    dict
        ``ran`` (cases run now), ``skipped``, ``workers`` (threads that ran them), ``seconds`` (wall).
    """
    t0 = time.perf_counter()
    count = {"skipped": 0}
    todo = _unique(cases, set(skip), count)
    ran = 0

    def done(row):
        nonlocal ran
        ran += 1
        sink(row)
        if progress is not None:
            progress(row)

    if workers == 0 and scheduler is None:
        for case in todo:
            interrupt.check()
            done(func(case))
            interrupt.check()
        return {"ran": ran, "skipped": count["skipped"], "workers": 1, "seconds": time.perf_counter() - t0}
    first = next(todo, None)
    if first is None:  # every case is done already: no cluster to start
        return {"ran": 0, "skipped": count["skipped"], "workers": 0, "seconds": time.perf_counter() - t0}
    todo = itertools.chain([first], todo)
    try:
        from dask.distributed import Client
    except ImportError:  # pragma: no cover - the sweep extra is not installed
        raise ProblemError(NO_DASK) from None
    cluster = None
    if scheduler is None:
        cluster = local_cluster(workers or os.cpu_count() or 1)
        client = Client(cluster)
    else:
        client = connect(scheduler)
    try:
        threads = max(1, sum(client.nthreads().values()))
        _drain(client, todo, func, done, blank)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return {"ran": ran, "skipped": count["skipped"], "workers": threads, "seconds": time.perf_counter() - t0}


def _unique(cases, done, count):
    """The cases whose key is neither in ``done`` nor met before (counting those in ``done``)."""
    met = set()
    for case in cases:
        k = case.key
        if k in met:
            continue
        met.add(k)
        if k in done:
            count["skipped"] += 1
            continue
        yield case


def _drain(client, todo, func, done, blank):
    """Submit cases as workers free up, each worker preferring the cases of its own groups.

    Building a case's NLPs costs about a second per structure and is paid once per worker process
    (:data:`snakeopt.planner._NLP_CACHE`), so the cases of one group (:attr:`Case.nlp_group`: the same
    problem text, modes, count and solver) are sent to the same worker ("home") while it has some,
    a worker with nothing of its own takes a group without a home, and only then another's case
    (so no worker idles). At most :data:`IN_FLIGHT_PER_THREAD` cases per thread are on a worker. A
    case whose worker died is submitted again (:data:`CASE_RETRIES`), alone on an idle worker, before
    it becomes a row; a case sent to a worker that has died since is taken back and sent again. With
    no worker in the cluster for :data:`NO_WORKERS_SECONDS` the sweep stops (PlanningError).
    """
    import collections

    from dask.distributed import as_completed

    ac = as_completed()
    pending = {}
    buffer = collections.deque()
    home, load, tries = {}, collections.Counter(), collections.Counter()
    slots = {}
    refreshed = [0.0]
    exhausted = [False]
    serial = itertools.count()  # every submission its own key (a case sent again is a new task)
    alone = {}  # worker -> the key of the case sent again that runs there with no other case
    no_workers_since = [None]

    def refresh():
        info = client.scheduler_info(n_workers=-1)["workers"] if _takes_n_workers(client) else \
            client.scheduler_info()["workers"]
        slots.clear()
        slots.update({w: IN_FLIGHT_PER_THREAD * max(1, int(v.get("nthreads", 1))) for w, v in info.items()})
        refreshed[0] = time.monotonic()
        if slots:
            no_workers_since[0] = None
        elif no_workers_since[0] is None:
            no_workers_since[0] = refreshed[0]
        for w in [w for w in alone if w not in slots]:
            del alone[w]
        # a case sent to a worker that has since died: the scheduler can leave it in "no-worker",
        # restricted to the dead address, for ever (seen in CI); it is taken back and sent again
        for key in [k for k, (_, w, _) in pending.items() if w not in slots]:
            case, w, fut = pending.pop(key)
            load[w] -= 1
            fut.cancel()
            fut.release()
            failed(case, "its worker died")

    def failed(case, why):
        """A case whose worker died: sent again (alone) or, after CASE_RETRIES, a row."""
        if tries[case.key] < CASE_RETRIES:  # perhaps it only ran beside the case that killed the worker
            tries[case.key] += 1
            buffer.appendleft(case)
            return
        row = blank(case)
        row["message"] = " ".join(f"worker failed: {why}".split())[:500]
        row["stage"] = "worker"
        done(row)

    def fill_buffer():
        while not exhausted[0] and len(buffer) < LOOKAHEAD:
            case = next(todo, None)
            if case is None:
                exhausted[0] = True
            else:
                buffer.append(case)

    def pick(w):
        fresh = [c for c in buffer if not tries[c.key]]
        own = next((c for c in fresh if home.get(c.nlp_group) == w), None)
        if own is None:
            own = next((c for c in fresh if c.nlp_group not in home or home[c.nlp_group] not in slots), None)
            if own is not None:
                home[own.nlp_group] = w
        if own is None and fresh:
            own = fresh[0]  # another worker's group: better than idling
        if own is not None:
            buffer.remove(own)
        return own

    def send(case, w):
        fut = client.submit(func, case, key=f"snakeopt-case-{case.key}-{next(serial)}", pure=False,
                            retries=0, workers=[w], allow_other_workers=not tries[case.key])
        pending[fut.key] = (case, w, fut)
        load[w] += 1
        ac.add(fut)

    def submit_all():
        fill_buffer()
        # cases sent again first, each alone on an idle worker (a killer takes no other case along)
        for case in [c for c in buffer if tries[c.key]]:
            w = next((w for w in slots if load[w] == 0 and w not in alone), None)
            if w is None:
                break
            buffer.remove(case)
            alone[w] = case.key
            send(case, w)
        waiting = any(tries[c.key] for c in buffer)
        for i, w in enumerate(slots):
            if waiting and i == 0:
                continue  # left to run empty, for the case waiting to run alone
            while w not in alone and load[w] < slots[w]:
                case = pick(w)
                if case is None:
                    break
                send(case, w)
                fill_buffer()

    refresh()
    submit_all()
    while pending or buffer:
        # finished futures only (as_completed never yields one that a dead worker's rescheduling
        # made "lost": dask.distributed.wait did, and its result() then waited for ever)
        batch = ac.next_batch(block=False) if ac.has_ready() else []
        if not batch:
            interrupt.check()  # a Ctrl-C is taken within a poll, not after the running cases
            if time.monotonic() - refreshed[0] > REFRESH_SECONDS:  # workers that joined or left the cluster
                refresh()
                submit_all()
                if no_workers_since[0] is not None and time.monotonic() - no_workers_since[0] > NO_WORKERS_SECONDS:
                    raise PlanningError(f"sweep: no worker in the cluster for {NO_WORKERS_SECONDS:g} s with "
                                        f"{len(pending) + len(buffer)} cases to run (the workers died and were not "
                                        f"restarted, or the scheduler has none); the rows so far are kept: run the "
                                        f"sweep again to resume, with fewer --workers or more memory per worker")
            time.sleep(0.05)
            continue
        for fut in batch:
            if fut.key not in pending:  # taken back from a dead worker by refresh (and cancelled)
                continue
            case, w, _ = pending.pop(fut.key)
            load[w] -= 1
            if alone.get(w) == case.key:
                del alone[w]
            try:
                row = _result(fut)
            except Exception as exc:  # the worker died (killed, out of memory) or the result was lost
                fut.release()
                failed(case, f"{type(exc).__name__}: {exc}")
                refresh()
                continue
            fut.release()
            done(row)
        submit_all()
        interrupt.check()


#: Seconds between looks at the cluster's workers while no case finishes (joined, left, died).
REFRESH_SECONDS = 2.0

#: Seconds to wait for the result of a future reported finished (its data is on a live worker).
RESULT_TIMEOUT = 10.0


def _result(fut):
    """The row of a future ``as_completed`` yielded, never waiting on a result that is gone.

    A finished future's result is fetched (within :data:`RESULT_TIMEOUT`); an erred one raises its
    exception; any other state -- "lost" when the worker holding a finished result died before it
    was fetched, "cancelled" -- raises at once: ``result()`` would wait for a recomputation that
    nothing asks for (a CI run hung there), and the case is submitted again or becomes a row.
    """
    if fut.status == "finished":
        return fut.result(timeout=RESULT_TIMEOUT)
    if fut.status == "error":
        raise fut.exception(timeout=RESULT_TIMEOUT)
    raise RuntimeError(f"the case's result was {fut.status} (its worker died)")


def _takes_n_workers(client):
    import inspect

    return "n_workers" in inspect.signature(client.scheduler_info).parameters
