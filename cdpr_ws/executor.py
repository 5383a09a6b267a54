"""Where batches of independent tasks run: local processes by default, a Dask distributed
cluster when a scheduler address is given. cdpr_ws never runs a scheduler of its own.

    >>> from cdpr_ws.executor import get_executor
    >>> with get_executor(workers=1) as ex:
    ...     sorted(r for _, r in ex.map_unordered(abs, [-2, 1]))
    [1, 2]

An executor's :meth:`~Executor.map_unordered` yields ``(position, result)`` pairs as
tasks finish. A task that raises yields its exception as the result (the caller decides
what a failed task means); the functions shipped must be importable module-level
functions (``cdpr_ws.design.evaluate_batch``), so a worker needs only ``pip install
cdpr-ws``.

A ``setup`` given to :meth:`~Executor.map_unordered` (a module-level function without
arguments, e.g. ``cdpr_ws.design._tune_malloc``) runs once in each process that runs the
tasks, before its first: a local pool's initializer, a Dask worker plugin, or once in the
calling process; never per task.

* :class:`LocalExecutor`: ``workers`` processes (spawned, so no state is shared by
  fork), or the calling process itself for one worker;
* :class:`DaskExecutor`: a ``distributed.Client`` on an existing scheduler
  (``tcp://HOST:PORT``, or ``DASK_SCHEDULER_ADDRESS``); tasks lost with a worker are
  re-run by the scheduler on another one. Needs the ``cluster`` extra.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any

from .errors import InputError
from .extras import require

__all__ = ["DaskExecutor", "Executor", "LocalExecutor", "get_executor"]

SCHEDULER_ENV = "DASK_SCHEDULER_ADDRESS"

CONNECT_TIMEOUT = 20.0
"""Longest wait for a Dask scheduler to answer before giving up [s]: a scheduler that
does not answer within it is an input error (a wrong address, a closed port)."""


class Executor:
    """The interface: :meth:`map_unordered`, :meth:`close`, a context manager.

    Attributes:
        workers: how many tasks run at once (for reports).
        kind: ``local`` or ``dask``.
    """

    workers: int = 1
    kind: str = "local"

    def map_unordered(
        self,
        fn: Callable[[Any], Any],
        items: Iterable[Any],
        *,
        setup: Callable[[], Any] | None = None,
    ) -> Iterator[tuple[int, Any]]:
        """Yield ``(position in items, fn(item) or the exception it raised)`` as done;
        ``setup()`` first, once in each process that runs tasks (module docstring)."""
        raise NotImplementedError

    def close(self) -> None:
        """Release the workers (or the cluster connection)."""

    def describe(self) -> dict[str, Any]:
        """JSON-ready description (kind, workers, address)."""
        return {"kind": self.kind, "workers": self.workers}

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


_SETUP_DONE: set[Callable[[], Any]] = set()
"""The setups already run in this process (:func:`run_setups`)."""


def run_setups(setups: Iterable[Callable[[], Any]]) -> None:
    """Run each setup not yet run in this process (a local pool's initializer, and the
    one-worker path in the calling process)."""
    for setup in setups:
        if setup not in _SETUP_DONE:
            setup()
            _SETUP_DONE.add(setup)


class LocalExecutor(Executor):
    """``workers`` local processes (default: every core); one worker runs in-process.

    The pool is started on first use and kept until :meth:`close`, so every process
    builds (or loads from the disk cache) its compiled model once per family. At most
    ``2 workers`` tasks are submitted ahead, so Ctrl-C cancels the rest at once. A
    ``setup`` is the pool's initializer (a setup the running pool was not started with
    restarts it once, with every setup given so far).
    """

    kind = "local"

    def __init__(self, workers: int | None = None) -> None:
        n = (os.cpu_count() or 1) if workers is None else int(workers)
        if n < 1:
            raise InputError(f"workers must be >= 1, got {workers}")
        self.workers = n
        self._pool: ProcessPoolExecutor | None = None
        self._setups: tuple[Callable[[], Any], ...] = ()

    def _get_pool(self, setup: Callable[[], Any] | None = None) -> ProcessPoolExecutor:
        if setup is not None and setup not in self._setups:
            self.close()  # its processes did not run it: start them again with it
            self._setups = (*self._setups, setup)
        if self._pool is None:
            ctx = multiprocessing.get_context("spawn")
            self._pool = ProcessPoolExecutor(
                max_workers=self.workers,
                mp_context=ctx,
                initializer=run_setups if self._setups else None,
                initargs=(self._setups,) if self._setups else (),
            )
        return self._pool

    def map_unordered(
        self,
        fn: Callable[[Any], Any],
        items: Iterable[Any],
        *,
        setup: Callable[[], Any] | None = None,
    ) -> Iterator[tuple[int, Any]]:
        items = list(items)
        if self.workers == 1:
            if setup is not None and items:
                run_setups((setup,))
            for i, item in enumerate(items):
                try:
                    result = fn(item)
                except Exception as err:
                    result = err
                yield i, result
            return
        pool = self._get_pool(setup)
        pending: dict[Any, int] = {}
        it = iter(enumerate(items))
        try:
            for i, item in it:
                pending[pool.submit(fn, item)] = i
                if len(pending) >= 2 * self.workers:
                    break
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    i = pending.pop(fut)
                    err = fut.exception()
                    yield i, (err if err is not None else fut.result())
                    nxt = next(it, None)
                    if nxt is not None:
                        pending[pool.submit(fn, nxt[1])] = nxt[0]
        except BaseException:
            for fut in pending:
                fut.cancel()
            raise

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class DaskExecutor(Executor):
    """Tasks on a Dask distributed cluster through an existing scheduler.

    Args:
        address: ``tcp://HOST:PORT`` (or ``tls://``) of a running ``dask scheduler``;
            None: the ``DASK_SCHEDULER_ADDRESS`` environment variable.
        client: an existing ``distributed.Client`` instead (tests pass a LocalCluster's).
        retries: times the scheduler re-runs a task whose worker died, on top of its
            own ``allowed-failures``.
        timeout: longest wait for the scheduler to answer [s] (:data:`CONNECT_TIMEOUT`).

    Raises:
        InputError: no address, an address scheme Dask does not take (``http://``), or
            no scheduler answering there within ``timeout``.
    """

    kind = "dask"

    def __init__(
        self,
        address: str | None = None,
        *,
        client: Any = None,
        retries: int = 2,
        timeout: float = CONNECT_TIMEOUT,
    ):
        distributed = require("distributed", "running on a Dask cluster", "cluster")
        self._own = client is None
        if client is None:
            address = address or os.environ.get(SCHEDULER_ENV)
            if not address:
                raise InputError(
                    f"no Dask scheduler address: give --scheduler tcp://HOST:PORT or set "
                    f"{SCHEDULER_ENV}"
                )
            _check_scheme(address, distributed)
            _probe_scheduler(address, timeout)
            try:
                client = distributed.Client(address, timeout=f"{timeout}s")
            except (OSError, TimeoutError, ValueError) as err:
                raise InputError(f"cannot reach the Dask scheduler at {address}: {err}") from err
        self.client = client
        self.address = client.scheduler.address
        self.retries = int(retries)
        self._distributed = distributed
        self.workers = max(1, sum(client.nthreads().values()))
        self._setups: set[Callable[[], Any]] = set()

    def map_unordered(
        self,
        fn: Callable[[Any], Any],
        items: Iterable[Any],
        *,
        setup: Callable[[], Any] | None = None,
    ) -> Iterator[tuple[int, Any]]:
        items = list(items)
        if not items:
            return
        if setup is not None and setup not in self._setups:
            # a worker plugin: run by every worker of the cluster, and by each that joins
            self.client.register_plugin(_setup_plugin(self._distributed, setup))
            self._setups.add(setup)
        futures = self.client.map(fn, items, pure=False, retries=self.retries)
        where = {f.key: i for i, f in enumerate(futures)}
        done = self._distributed.as_completed(futures)
        try:
            for fut in done:
                i = where[fut.key]
                if fut.status == "finished":
                    result = fut.result()
                elif fut.status == "lost":
                    # it finished, but its worker died before the result was fetched: the
                    # scheduler recomputes it for this future, and result() waits for that
                    try:
                        result = fut.result()
                    except Exception as err:  # reported as the design's error
                        result = err
                elif fut.status == "error":
                    result = fut.exception()  # KilledWorker too: lost beyond retries
                else:
                    result = RuntimeError(f"Dask task {fut.key} ended {fut.status}")
                fut.release()
                yield i, result
        except BaseException:
            self.client.cancel(futures)
            raise

    def describe(self) -> dict[str, Any]:
        return {"kind": self.kind, "workers": self.workers, "address": self.address}

    def close(self) -> None:
        if self._own:
            self.client.close()


def _setup_plugin(distributed: Any, setup: Callable[[], Any]) -> Any:
    """A Dask worker plugin that runs ``setup()`` once on each worker (when registered,
    and on a worker that joins later). Its class derives from ``distributed``'s
    ``WorkerPlugin`` (Dask takes no other), so it is made here, where that module is
    loaded (the ``cluster`` extra), and shipped by value."""

    class SetupPlugin(distributed.diagnostics.plugin.WorkerPlugin):
        idempotent = True  # registered again (another client): not run again

        def __init__(self) -> None:
            self.name = f"cdpr_ws-setup-{setup.__module__}.{setup.__qualname__}"

        def setup(self, worker: Any) -> None:
            setup_fn()

    setup_fn = setup
    return SetupPlugin()


def _check_scheme(address: str, distributed: Any) -> None:
    """InputError when Dask has no transport for the address's scheme (``http://``)."""
    scheme = address.split("://", 1)[0] if "://" in address else "tcp"
    known = sorted(distributed.comm.registry.backends)
    if scheme not in known:
        raise InputError(
            f"scheduler address {address!r}: Dask takes no {scheme}:// address; give "
            f"{' or '.join(f'{k}://HOST:PORT' for k in known if k in ('tcp', 'tls'))}"
        )


def _probe_scheduler(address: str, timeout: float) -> None:
    """Connect to ``address``, ask the scheduler who it is, all within ``timeout`` [s]
    (a port that accepts but never answers would otherwise hold ``Client`` for ever)."""
    import asyncio

    from distributed.comm import connect
    from distributed.security import Security

    async def identity() -> Any:
        comm = await connect(address, timeout=timeout, **Security().get_connection_args("client"))
        try:
            await comm.write({"op": "identity"})
            return await comm.read()
        finally:
            await comm.close()

    try:
        reply = asyncio.run(asyncio.wait_for(identity(), timeout))
    except (OSError, TimeoutError, asyncio.TimeoutError, ValueError) as err:
        why = str(err) or type(err).__name__
        raise InputError(
            f"cannot reach a Dask scheduler at {address} within {timeout:g} s: {why}"
        ) from err
    if not isinstance(reply, dict) or reply.get("type") != "Scheduler":
        raise InputError(f"{address} answered, but not as a Dask scheduler")


def get_executor(
    workers: int | None = None,
    scheduler: str | None = None,
    *,
    client: Any = None,
    timeout: float = CONNECT_TIMEOUT,
) -> Executor:
    """A :class:`DaskExecutor` when ``scheduler`` (or ``client``, or the
    ``DASK_SCHEDULER_ADDRESS`` variable) is given, else a :class:`LocalExecutor`;
    ``timeout`` is the longest wait for the scheduler to answer [s]."""
    if client is not None or scheduler or os.environ.get(SCHEDULER_ENV):
        return DaskExecutor(scheduler, client=client, timeout=timeout)
    return LocalExecutor(workers)
