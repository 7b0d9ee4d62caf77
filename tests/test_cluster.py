"""snakeopt.cluster: the results table (streamed, resumable) and cases run on a 2-worker Dask
LocalCluster on the loopback address, against the same cases run in this process."""

import os
from importlib import resources

import pytest

from snakeopt import cluster, study
from snakeopt.cluster import ResultsTable, run_cases
from snakeopt.compare import TABLE_SKIPPED, compare_tables
from snakeopt.errors import PlanningError, ProblemError
from snakeopt.study import COLUMNS, run_case
from snakeopt.sweep import Case


def _text(name):
    return (resources.files("snakeopt") / "data" / f"{name}.toml").read_text()


def _row(key, **kw):
    r = dict.fromkeys(COLUMNS)
    r.update(key=key, problem="p", success=True, seconds=1.5, links=5, max_G_linear=1e-3, message="a, \"quoted\"\nline")
    r.update(kw)
    return r


def test_rows_are_flushed_one_by_one_and_read_back_typed(tmp_path):
    path = tmp_path / "results.csv"
    t = ResultsTable(path, COLUMNS)
    assert t.open() == set()
    t.append(_row("k1"))
    # another reader sees the row before the table is closed (streamed, not held in memory)
    back = ResultsTable.read(path)
    assert [r["key"] for r in back] == ["k1"]
    r = back[0]
    assert r["success"] is True and r["links"] == 5 and r["seconds"] == 1.5 and r["max_G_linear"] == 1e-3
    assert r["message"] == "a, \"quoted\"\nline" and r["stage"] is None
    t.append(_row("k2", success=False, min_clearance=float("inf")))
    t.close()
    assert ResultsTable.read(path)[1]["min_clearance"] == float("inf")
    assert ResultsTable(path, COLUMNS).open() == {"k1", "k2"}


def test_a_row_cut_off_by_a_killed_run_is_dropped_on_resume(tmp_path):
    path = tmp_path / "results.csv"
    with ResultsTable(path, COLUMNS) as t:
        t.open()
        t.append(_row("k1"))
    with open(path, "a") as fh:
        fh.write("k2,p,,,5,fou")  # a row half written, no newline
    t = ResultsTable(path, COLUMNS)
    assert t.open() == {"k1"}
    t.append(_row("k3"))
    t.close()
    assert [r["key"] for r in ResultsTable.read(path)] == ["k1", "k3"]


def test_a_table_of_another_kind_is_refused(tmp_path):
    path = tmp_path / "results.csv"
    path.write_text("a,b,c\n1,2,3\n")
    with pytest.raises(ProblemError, match="another kind of table"):
        ResultsTable(path, COLUMNS).open()
    with pytest.raises(ProblemError, match="header of a snakeopt sweep table"):
        ResultsTable.read(path, (COLUMNS,))
    os.mkfifo(tmp_path / "fifo.csv")
    with pytest.raises(ProblemError, match="regular file"):
        ResultsTable(tmp_path / "fifo.csv", COLUMNS).open()


def test_the_table_size_cap_trips(tmp_path, monkeypatch):
    path = tmp_path / "results.csv"
    with ResultsTable(path, COLUMNS) as t:
        t.open()
        t.append(_row("k1"))
    size = os.path.getsize(path)
    monkeypatch.setattr(cluster, "MAX_TABLE_BYTES", size)
    assert len(ResultsTable.read(path)) == 1
    monkeypatch.setattr(cluster, "MAX_TABLE_BYTES", size - 1)
    with pytest.raises(ProblemError, match=f"at most {size - 1} bytes"):
        ResultsTable.read(path)


def _cases():
    return [Case("paper_fig5", _text("paper_fig5"), (("links", n), ("steps", 4))) for n in (5, 9)] + \
        [Case("broken", "name = 3\n"), Case("s_bend", _text("s_bend"), (("steps", 4),))]


def _explode(case):
    if case.problem == "broken":
        os._exit(3)  # the worker process dies
    return run_case(case)


@pytest.fixture(scope="module")
def serial_rows():
    rows = []
    info = run_cases(_cases(), run_case, rows.append, study.blank_row, workers=0)
    assert info["ran"] == 4 and info["skipped"] == 0
    return rows


def test_a_two_worker_local_cluster_gives_the_rows_of_this_process_and_resumes(serial_rows, tmp_path):
    rows = []
    info = run_cases(_cases() + _cases()[:1], run_case, rows.append, study.blank_row, workers=2)
    assert info["ran"] == 4 and info["workers"] == 2  # the repeated case ran once
    assert sorted(r["key"] for r in rows) == sorted(r["key"] for r in serial_rows)
    assert not compare_tables(rows, serial_rows, rtol=1e-9, atol=1e-12)  # every column but timings
    assert all(r["peak_rss_mb"] > 0 for r in rows)
    broken = next(r for r in rows if r["problem"] == "broken")
    assert not broken["success"] and broken["stage"] == "load" and "missing required key" in broken["message"]
    # a second run with the keys done runs nothing and starts no cluster
    again = []
    info = run_cases(_cases(), run_case, again.append, study.blank_row, workers=2, skip={r["key"] for r in rows})
    assert info == {"ran": 0, "skipped": 4, "workers": 0, "seconds": info["seconds"]} and again == []
    assert TABLE_SKIPPED <= set(COLUMNS)


def test_a_worker_that_dies_is_a_row_and_the_sweep_goes_on():
    rows = []
    info = run_cases(_cases(), _explode, rows.append, study.blank_row, workers=2)
    assert info["ran"] == 4
    dead = next(r for r in rows if r["problem"] == "broken")
    assert dead["stage"] == "worker" and not dead["success"] and dead["message"].startswith("worker failed: ")
    assert sum(r["success"] for r in rows) == 3


def test_a_scheduler_without_workers_stops_the_sweep_with_one_line(monkeypatch):
    """Cases to run and no worker to run them (the workers died, or a scheduler has none): the sweep
    stops after NO_WORKERS_SECONDS with one line instead of polling for ever."""
    from dask.distributed import LocalCluster

    monkeypatch.setattr(cluster, "NO_WORKERS_SECONDS", 1.0)
    monkeypatch.setattr(cluster, "REFRESH_SECONDS", 0.2)
    rows = []
    with LocalCluster(n_workers=0, processes=True, host="127.0.0.1", dashboard_address=None) as empty:
        with pytest.raises(PlanningError, match=r"sweep: no worker in the cluster for 1 s with 4 cases to run"):
            run_cases(_cases(), run_case, rows.append, study.blank_row, scheduler=empty.scheduler_address)
    assert rows == []


def test_a_scheduler_that_is_not_there_is_one_line(monkeypatch):
    monkeypatch.setattr(cluster, "CONNECT_TIMEOUT", "1s")
    with pytest.raises(ProblemError, match="--scheduler: cannot connect to the Dask scheduler"):
        run_cases(_cases()[:1], run_case, lambda r: None, study.blank_row, scheduler="tcp://127.0.0.1:9")


def test_keys_and_labels_that_look_like_numbers_stay_text(tmp_path):
    path = tmp_path / "results.csv"
    with ResultsTable(path, COLUMNS) as t:
        t.open()
        t.append(_row("2006266227422180", problem="1", modes="fourier", collision_frames_linear="3"))
        t.append(_row("12e4567890abcdef".replace("abcdef", "123456"), problem="nan"))
    rows = ResultsTable.read(path)
    assert [r["key"] for r in rows] == ["2006266227422180", "12e4567890123456"]
    assert rows[0]["problem"] == "1" and rows[1]["problem"] == "nan" and rows[0]["collision_frames_linear"] == "3"
    assert ResultsTable(path, COLUMNS).open() == {"2006266227422180", "12e4567890123456"}


@pytest.mark.parametrize("damage, words", [
    (lambda text: text.replace("\n", '\ndeadbeef,"oops\n', 1), "expected a row of 37 fields"),
    (lambda text: text + "k9,p\n", "line 4: expected a row of"),  # k1's message spans lines 2-3
    (lambda text: text + "k9," + "x" * 200_000 + "\n", "not a CSV table"),
])
def test_a_damaged_table_is_refused_before_anything_runs(tmp_path, damage, words):
    path = tmp_path / "results.csv"
    with ResultsTable(path, COLUMNS) as t:
        t.open()
        t.append(_row("k1"))
    path.write_text(damage(path.read_text()))
    with pytest.raises(ProblemError, match=words):
        ResultsTable(path, COLUMNS).open()


def test_a_table_that_is_not_utf8_is_refused(tmp_path):
    path = tmp_path / "results.csv"
    path.write_bytes(",".join(COLUMNS).encode() + b"\n\xff\xfe\n")
    with pytest.raises(ProblemError, match="not a CSV table"):
        ResultsTable(path, COLUMNS).open()


def test_the_table_size_cap_trips_on_resume_too(tmp_path, monkeypatch):
    path = tmp_path / "results.csv"
    with ResultsTable(path, COLUMNS) as t:
        t.open()
        t.append(_row("k1"))
    monkeypatch.setattr(cluster, "MAX_TABLE_BYTES", os.path.getsize(path))
    assert ResultsTable(path, COLUMNS).open() == {"k1"}
    monkeypatch.setattr(cluster, "MAX_TABLE_BYTES", os.path.getsize(path) - 1)
    with pytest.raises(ProblemError, match="at most"):
        ResultsTable(path, COLUMNS).open()


def test_duplicated_keys_are_a_difference():
    a = [_row("k1"), _row("k1")]
    d = compare_tables(a, [_row("k1")])
    assert [x.detail for x in d] == ["more than one row in the first table"]
    # the scheduling columns are not results
    assert not compare_tables([_row("k1", plan_reused=True, seconds=9.0)], [_row("k1", plan_reused=False)])


def test_a_tls_scheduler_without_certificates_is_one_line(monkeypatch):
    monkeypatch.setattr(cluster, "CONNECT_TIMEOUT", "1s")
    with pytest.raises(ProblemError, match="--scheduler: cannot connect to the Dask scheduler"):
        run_cases(_cases()[:1], run_case, lambda r: None, study.blank_row, scheduler="tls://127.0.0.1:1")


def test_only_a_few_cases_are_read_ahead_or_in_flight(monkeypatch):
    """A sweep of many cases holds only LOOKAHEAD read-ahead cases and IN_FLIGHT_PER_THREAD per
    worker thread at a time: counted as the cases are drawn from the (lazy) iterable."""
    monkeypatch.setattr(cluster, "LOOKAHEAD", 2)
    monkeypatch.setattr(cluster, "IN_FLIGHT_PER_THREAD", 1)
    drawn, done, most = [0], [0], [0]

    def cases():
        for i in range(12):
            drawn[0] += 1
            yield Case(f"bad{i}", f"name = {i}\n")  # fails at once: a load row

    def sink(row):
        done[0] += 1
        most[0] = max(most[0], drawn[0] - done[0])

    info = run_cases(cases(), run_case, sink, study.blank_row, workers=2)
    assert info["ran"] == 12 and done[0] == 12
    assert most[0] <= 2 + 2 * 1  # read ahead + in flight on two single-threaded workers


def test_reading_a_damaged_table_is_one_line_not_a_traceback(tmp_path):
    path = tmp_path / "results.csv"
    path.write_text(",".join(COLUMNS) + "\n" + ",".join(["k1"] + ["x"] * (len(COLUMNS) + 2)) + "\n")
    with pytest.raises(ProblemError, match="line 2: expected a row of"):
        ResultsTable.read(path)
    path.write_text(",".join(COLUMNS) + "\nk1,p\n")
    with pytest.raises(ProblemError, match="line 2: expected a row of"):
        ResultsTable.read(path)


def test_a_lost_result_is_not_waited_for():
    """A future as_completed yields whose data died with its worker ("lost") raises at once, so the
    case is submitted again (run_cases) instead of result() waiting for ever (a CI run hung there)."""

    class Lost:
        status = "lost"

        def result(self, timeout=None):  # what dask's would do: wait for a recomputation
            raise AssertionError("waited on a lost result")

    with pytest.raises(RuntimeError, match="the case's result was lost"):
        cluster._result(Lost())

    class Finished:
        status = "finished"

        def result(self, timeout=None):
            assert timeout == cluster.RESULT_TIMEOUT  # even a finished one is fetched within a bound
            return {"key": "k"}

    assert cluster._result(Finished()) == {"key": "k"}
