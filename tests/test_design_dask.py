"""Design sweeps on a Dask distributed LocalCluster (127.0.0.1, 2 worker processes):
the same table as the local run, nothing lost with a killed worker, failing designs as
rows."""

from __future__ import annotations

import logging
import os
import signal
import sys
import threading

import pytest

from cdpr_ws.design import load_spec, read_results, run_sweep, sample_designs
from cdpr_ws.executor import DaskExecutor, LocalExecutor, get_executor

from .design_helpers import FAILING, table, write_spec

distributed = pytest.importorskip("distributed")  # the test extra installs it


@pytest.fixture(scope="module")
def client():
    cluster = distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        silence_logs=logging.ERROR,
    )
    with distributed.Client(cluster) as c:
        yield c
    cluster.close()


@pytest.fixture(scope="module")
def spec(tmp_path_factory):
    return load_spec(write_spec(tmp_path_factory.mktemp("spec"), extra=FAILING))


def _designs(spec, n: int = 8):
    return sample_designs(spec, "sobol", n, seed=11)


def test_the_cluster_gives_the_table_of_the_local_run(client, spec, tmp_path) -> None:
    designs = _designs(spec)
    local = run_sweep(spec, designs, tmp_path / "local", executor=LocalExecutor(1))
    ex = get_executor(client=client)
    assert isinstance(ex, DaskExecutor) and ex.workers == 2
    dask = run_sweep(spec, designs, tmp_path / "dask", executor=ex)
    assert len(dask.rows) == len(local.rows) == 8
    assert table(dask.rows) == table(local.rows)
    ran_on = client.run(os.getpid)
    assert len(ran_on) == 2 and os.getpid() not in ran_on.values()


def test_batches_of_designs_on_the_cluster_give_the_local_table(
    client, spec, tmp_path, monkeypatch
) -> None:
    # several designs per task (a large sweep's batches, here 3 per task for 8 designs:
    # one short batch), each row where it belongs, the failing designs among them
    from cdpr_ws import design

    assert design._batch_size(DaskExecutor(client=client), 10_000) == design.DASK_BATCH
    assert design._batch_size(DaskExecutor(client=client), 40) == 2  # 8 tasks per worker
    assert design._batch_size(LocalExecutor(2), 10_000) == 1
    designs = [*_designs(spec, 7), {**spec.midpoint(), "t_min": 50.0, "t_max": 20.0}]
    local = run_sweep(spec, designs, tmp_path / "local", executor=LocalExecutor(1))
    monkeypatch.setattr(design, "_batch_size", lambda ex, n: 3)
    seen: list[int] = []
    dask = run_sweep(
        spec,
        designs,
        tmp_path / "dask",
        executor=DaskExecutor(client=client),
        progress=lambda d, t: seen.append(d),
    )
    assert table(dask.rows) == table(local.rows)
    errors = [r["index"] for r in dask.rows if r["status"] == "error"]
    assert 7 in errors and errors == [r["index"] for r in local.rows if r["status"] == "error"]
    assert seen == list(range(9))  # every design counted once


def test_a_batch_the_executor_lost_is_a_row_per_design(spec, tmp_path, monkeypatch) -> None:
    from cdpr_ws import design
    from cdpr_ws.executor import Executor

    class Losing(Executor):
        kind, workers = "dask", 1

        def map_unordered(self, fn, items, *, setup=None):
            for i, item in enumerate(items):
                yield i, (RuntimeError("KilledWorker") if i == 1 else fn(item))

    monkeypatch.setattr(design, "_batch_size", lambda ex, n: 2)
    designs = _designs(spec, 5)
    res = run_sweep(spec, designs, tmp_path / "o", executor=Losing())
    lost = [r["index"] for r in res.rows if "executor lost" in r["error"]]
    assert lost == [2, 3]  # the second batch's two designs
    assert "KilledWorker" in res.rows[2]["error"]
    assert sum(r["status"] == "ok" for r in res.rows) == 3


def test_a_failing_design_is_a_row_on_the_cluster(client, spec, tmp_path) -> None:
    designs = [
        {**spec.midpoint(), "t_min": 50.0, "t_max": 20.0},
        {**spec.midpoint(), "t_min": 0.0, "t_max": 80.0},
    ]
    res = run_sweep(spec, designs, tmp_path / "o", executor=DaskExecutor(client=client))
    assert [r["status"] for r in res.rows] == ["error", "ok"]
    assert "t_min must be < t_max" in res.rows[0]["error"]
    on_disk = read_results(tmp_path / "o" / "results.csv")
    assert [r["status"] for r in on_disk] == ["error", "ok"]


def test_a_worker_killed_mid_sweep_loses_nothing(client, tmp_path) -> None:
    spec = load_spec(write_spec(tmp_path, step=0.2))  # designs long enough to be in flight
    designs = _designs(spec, 10)
    local = run_sweep(spec, designs, tmp_path / "local", executor=LocalExecutor(1))
    pids = client.run(os.getpid)
    killed = threading.Event()
    lost: list[int] = []

    def kill_one(done: int, total: int) -> None:
        if done == 2 and not killed.is_set():
            killed.set()
            # a worker with a design in flight (assigned to it, not finished)
            busy = {w: keys for w, keys in client.processing().items() if keys}
            worker = next(iter(busy))
            lost.append(len(busy[worker]))
            os.kill(pids[worker], signal.SIGKILL)

    res = run_sweep(
        spec, designs, tmp_path / "dask", executor=DaskExecutor(client=client), progress=kill_one
    )
    assert killed.is_set() and lost[0] >= 1  # the killed worker held designs in flight
    ids = [r["id"] for r in read_results(tmp_path / "dask" / "results.csv")]
    assert len(ids) == len(set(ids)) == 10
    assert table(res.rows) == table(local.rows)
    assert not any("executor lost" in r["error"] for r in res.rows)


def test_cli_scheduler_option_and_environment(client, spec, tmp_path, monkeypatch, capsys):
    from cdpr_ws.cli import main

    path = write_spec(tmp_path)
    address = client.scheduler.address
    args = ["design", "sweep", str(path), "-n", "3", "--json"]
    assert main([*args, "--out", str(tmp_path / "a"), "--scheduler", address]) == 0
    out = capsys.readouterr().out
    assert '"kind": "dask"' in out and address in out
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", address)
    assert main([*args, "--out", str(tmp_path / "b")]) == 0
    assert '"kind": "dask"' in capsys.readouterr().out
    a = read_results(tmp_path / "a" / "results.csv")
    b = read_results(tmp_path / "b" / "results.csv")
    assert table(a) == table(b) and len(a) == 3


def test_a_scheduler_that_never_answers_fails_within_its_timeout(tmp_path, capsys) -> None:
    """A port on 127.0.0.1 that accepts connections and never speaks: the sweep is one
    line, exit 2, once the timeout has passed and not much later (it used to wait for
    ever; a closed port took 27-49 s against a 20 s timeout)."""
    import socket
    import time

    from cdpr_ws.cli import main

    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(8)
    address = f"tcp://127.0.0.1:{listener.getsockname()[1]}"
    path = write_spec(tmp_path)
    args = ["design", "sweep", str(path), "--out", str(tmp_path / "o"), "-n", "1"]
    try:
        t0 = time.monotonic()
        code = main([*args, "--scheduler", address, "--scheduler-timeout", "2"])
        elapsed = time.monotonic() - t0
    finally:
        listener.close()
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "within 2 s" in err
    assert 1.5 <= elapsed < 2.0 + 8.0  # the timeout, plus start-up on a loaded machine
    assert not (tmp_path / "o" / "results.csv").exists()


def test_optimize_on_the_cluster_gives_the_local_study(client, tmp_path) -> None:
    """The same seed and batch: the Dask run proposes and records the designs of the
    local run, whatever order the workers finish in."""
    from cdpr_ws.design_optimize import optimize

    spec = load_spec(write_spec(tmp_path))
    kw = {"seed": 5, "batch": 2}
    local = optimize(spec, ["sfw", "min_rsfw"], 6, tmp_path / "l", executor=LocalExecutor(1), **kw)
    dask = optimize(
        spec, ["sfw", "min_rsfw"], 6, tmp_path / "d", executor=DaskExecutor(client=client), **kw
    )
    assert [h["id"] for h in dask.history] == [h["id"] for h in local.history]
    assert table(dask.history) == table(local.history)
    assert [r["id"] for r in dask.pareto] == [r["id"] for r in local.pareto]


def test_dask_workers_get_the_allocator_thresholds(client, spec, tmp_path) -> None:
    # the nanny sets MALLOC_TRIM_THRESHOLD_ (glibc then mmaps every temporary over
    # 128 kB); a worker that evaluated a design has set MALLOC_THRESHOLDS instead
    assert all(client.run(lambda: "MALLOC_TRIM_THRESHOLD_" in os.environ).values())
    run_sweep(spec, _designs(spec, 4), tmp_path / "o", executor=DaskExecutor(client=client))
    states = client.run(lambda: __import__("cdpr_ws.design").design._MALLOC.get("done"))
    # set by the worker plugin on every worker, whether or not it ran a design
    assert len(states) == 2 and all(states.values())


def test_the_allocator_thresholds_are_set_once_per_process(monkeypatch) -> None:
    import ctypes

    from cdpr_ws import design

    calls: list[tuple[int, int]] = []

    class Libc:
        def mallopt(self, param: int, value: int) -> int:
            calls.append((param, value))
            return 1

    monkeypatch.setattr(ctypes, "CDLL", lambda name: Libc())
    monkeypatch.setattr(design, "_MALLOC", {})
    assert design._tune_malloc() is sys.platform.startswith("linux")
    if sys.platform.startswith("linux"):
        assert calls == [(-3, design.MALLOC_THRESHOLDS[0]), (-1, design.MALLOC_THRESHOLDS[1])]
    design._tune_malloc()
    assert len(calls) <= 2  # once per process


_SETUP_RUNS: list[int] = []


def _count_setup() -> None:
    _SETUP_RUNS.append(os.getpid())


def _setup_probe(x: int) -> tuple[int, int, int]:
    """(pid, the setup's runs in this process, x): run in a worker."""
    return os.getpid(), _SETUP_RUNS.count(os.getpid()), x


@pytest.mark.parametrize("workers", [1, 2])
def test_a_setup_runs_once_per_process_before_its_tasks(workers, monkeypatch) -> None:
    """map_unordered's setup is a worker initializer: in each process that runs tasks it
    has run exactly once before the first task, over two maps of the same pool."""
    from cdpr_ws import executor

    monkeypatch.setattr(executor, "_SETUP_DONE", set())
    _SETUP_RUNS.clear()
    with LocalExecutor(workers) as ex:
        first = [r for _, r in ex.map_unordered(_setup_probe, range(12), setup=_count_setup)]
        again = [r for _, r in ex.map_unordered(_setup_probe, range(6), setup=_count_setup)]
    assert sorted(x for _, _, x in first) == list(range(12))
    assert {runs for _, runs, _ in first + again} == {1}
    if workers == 1:  # in the calling process, once over both maps
        assert _SETUP_RUNS == [os.getpid()]
    else:
        assert os.getpid() not in {pid for pid, _, _ in first + again}  # in the workers


def test_a_sweep_tunes_the_allocator_once_not_per_design(spec, tmp_path, monkeypatch):
    """run_sweep has its workers run _tune_malloc once (here the calling process, one
    worker), not evaluate_task per design; the rows are the same."""
    from cdpr_ws import design

    calls: list[int] = []
    monkeypatch.setattr(design, "_tune_malloc", lambda: calls.append(1) or True)
    designs = _designs(spec, 3)
    res = run_sweep(spec, designs, tmp_path / "o", executor=LocalExecutor(1))
    assert calls == [1] and res.evaluated == 3
    assert design.evaluate_task((spec, designs[0], 0))["id"] == res.rows[0]["id"]
    assert calls == [1]  # evaluate_task alone leaves the allocator alone
    again = run_sweep(spec, designs, tmp_path / "p", executor=LocalExecutor(1))
    assert table(again.rows) == table(res.rows)
