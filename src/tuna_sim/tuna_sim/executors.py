"""Where the sweep's cells and the optimiser's trials run (no ROS): the one seam both use.

An executor has ``imap_unordered(fn, tasks)``, an iterator over ``fn(task)`` for every task in
any order (each result carries its task's number: sweep.run_cells and optimize.run_trials put
the results back in cell / trial order, so the outputs do not depend on the completion order),
and ``close(cancel=False)``. ``fn`` is a module-level function and the tasks are picklable.
Every evaluation depends only on its task (the parameters and the seed), so every executor
gives the same results to the bit.

  local  :class:`LocalExecutor`: ``workers`` processes of this machine (1: in this process),
         forked once the compiled kernels are loaded (sweep.pool_context).
  ray    :class:`RayExecutor`: one Ray task per evaluation (1 CPU each) on the cluster at
         ``address`` (``ray start --head`` on one node, ``ray start --address`` on the others:
         docs/cluster.md), or on a Ray started in this process when no address is given (then
         ``RAY_ADDRESS`` is used if set). Ray is an optional extra (requirements-ray.txt,
         ``make ray``), imported only when this executor is made.
"""

import os
import signal
import socket
from typing import Any, Callable, Dict, Iterator, List, Optional, Sequence

RAY_EXTRA = ('the ray executor needs Ray, an optional extra: make ray '
             '(pip install -r requirements-ray.txt)')


class ExecutorError(RuntimeError):
    """An executor that cannot be made (Ray missing, no cluster at the address), with the
    reason in one line."""


class LocalExecutor:
    """Tasks in ``workers`` processes of this machine (1: in this process). ``warm`` is called
    here first (it loads the compiled kernels, which forked workers then inherit; from a fork
    server when rclpy is loaded, sweep.pool_context). The workers ignore SIGINT (the caller
    handles Ctrl-C and closes with ``cancel``) and are kept until :meth:`close`."""

    name = 'local'

    def __init__(self, workers: int = 1, warm: Optional[Callable[[], None]] = None) -> None:
        if not (isinstance(workers, int) and workers >= 1):
            raise ValueError('workers must be a positive integer')
        self.workers = workers
        self._pool = None
        if warm is not None:
            warm()
        if workers > 1:
            from .sweep import pool_context
            self._pool = pool_context().Pool(workers, initializer=_ignore_sigint)

    def describe(self) -> str:
        """Where the tasks run, for a summary line."""
        return f'{self.workers} local worker{"s" if self.workers > 1 else ""}'

    def imap_unordered(self, fn: Callable[[Any], Any], tasks: Sequence[Any]) -> Iterator[Any]:
        if self._pool is None:
            return map(fn, tasks)
        return self._pool.imap_unordered(fn, tasks)

    def close(self, cancel: bool = False) -> None:
        """Wait for the workers to finish (``cancel``: stop them at once)."""
        if self._pool is not None:
            if cancel:
                self._pool.terminate()
            else:
                self._pool.close()
            self._pool.join()
            self._pool = None


def _ignore_sigint() -> None:
    """Workers leave Ctrl-C to the process that handles the results."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def import_ray() -> Any:
    """The ray module; ExecutorError (RAY_EXTRA) when it is not installed."""
    try:
        import ray
    except ImportError as exc:
        raise ExecutorError(RAY_EXTRA) from exc
    return ray


def _probe() -> str:
    """Run on a Ray worker first: it imports what the tasks need (the sweep and the optimiser
    with their compiled kernels' modules), so a node without the tuna packages fails here,
    once, with one reason."""
    from . import optimize, sweep  # noqa: F401
    return os.path.dirname(os.path.abspath(sweep.__file__))


class RayExecutor:
    """Tasks as Ray tasks (``num_cpus=1`` each) on the cluster at ``address`` (host:port of
    its head, as ``ray start --head`` prints it; None: a Ray of this process's own, or
    ``RAY_ADDRESS``). ``workers``: at most that many tasks submitted at once (None: four per
    CPU of the cluster, which runs one per CPU); for a Ray of its own, also its CPUs (None:
    this machine's cores). ``runtime_env``: Ray's runtime environment of the job (e.g. a
    working_dir or env_vars for nodes without the tuna install; docs/cluster.md).

    A Ray of its own runs without the dashboard, on the loopback address (Ray's single-machine
    mode, RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0) and without usage statistics, unless those
    variables are set. The workers must import the tuna packages (the same checkout
    and venv on every node, started from ``scripts/with-env``): a first task checks it, and
    ExecutorError gives the reason otherwise. ``warm`` is not used (the workers load the
    compiled kernels from numba's cache with their first task)."""

    name = 'ray'

    def __init__(self, workers: Optional[int] = None, warm: Optional[Callable[[], None]] = None,
                 address: Optional[str] = None,
                 runtime_env: Optional[Dict[str, Any]] = None) -> None:
        if workers is not None and not (isinstance(workers, int) and workers >= 1):
            raise ValueError('workers must be a positive integer or None')
        own = address is None and not os.environ.get('RAY_ADDRESS')
        if own:   # read when ray is imported: a Ray of this process's own on 127.0.0.1 only
            os.environ.setdefault('RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER', '0')
            os.environ.setdefault('RAY_USAGE_STATS_ENABLED', '0')
        ray = import_ray()
        import logging
        self.workers = workers
        self.address = address
        self._ray = ray
        self._remote: Dict[Any, Any] = {}
        self._pending: List[Any] = []
        kw: Dict[str, Any] = {'logging_level': logging.WARNING, 'runtime_env': runtime_env}
        if own:
            kw.update(include_dashboard=False, num_cpus=workers)
        if address is not None:
            _reachable(address)
        try:
            ray.init(address=address, **kw)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            where = f'at {address}' if address else 'of this process'
            raise ExecutorError(f'no Ray cluster {where}: {_reason(exc)}') from exc
        try:
            self.cpus = int(ray.cluster_resources().get('CPU', 0))
            ray.get(ray.remote(num_cpus=1, max_retries=0)(_probe).remote())
        except Exception as exc:   # a worker that cannot import tuna_sim, a dead cluster
            ray.shutdown()
            raise ExecutorError('the Ray workers cannot run the tuna tasks (start each node '
                                'from the tuna environment, scripts/with-env ray start ...; '
                                f'docs/cluster.md): {_reason(exc)}') from exc

    def describe(self) -> str:
        where = f'the Ray cluster at {self.address}' if self.address else 'a Ray of its own'
        cap = f', at most {self.workers} at once' if self.workers else ''
        return f'{where} ({self.cpus} CPUs{cap})'

    def imap_unordered(self, fn: Callable[[Any], Any], tasks: Sequence[Any]) -> Iterator[Any]:
        ray = self._ray
        if fn not in self._remote:
            self._remote[fn] = ray.remote(num_cpus=1)(fn)
        remote = self._remote[fn]
        todo = iter(tasks)
        limit = self.workers or 4 * max(self.cpus, 1)
        pending = self._pending

        def submit(k: int) -> None:
            for task in todo:
                pending.append(remote.remote(task))
                k -= 1
                if k <= 0:
                    return
        submit(max(limit, 1))
        while pending:
            ready, _ = ray.wait(pending, num_returns=1)
            pending.remove(ready[0])
            result = ray.get(ready[0])
            submit(1)
            yield result

    def close(self, cancel: bool = False) -> None:
        """Disconnect from the cluster (a Ray of its own stops); ``cancel``: the tasks still
        under way are cancelled first."""
        ray = self._ray
        if not ray.is_initialized():
            return
        if cancel:
            for ref in self._pending:
                try:
                    ray.cancel(ref, force=True)
                except Exception:   # already finished or its worker gone
                    pass
        self._pending.clear()
        ray.shutdown()


def _reachable(address: str, timeout: float = 5.0) -> None:
    """ExecutorError unless something accepts a TCP connection at ``address`` (host:port;
    Ray's own words such as 'auto' are left to Ray): ray.init retries an address where no
    head listens for minutes."""
    host, sep, port = address.rpartition(':')
    if not sep or not port.isdigit():
        return
    try:
        socket.create_connection((host.strip('[]') or '127.0.0.1', int(port)), timeout).close()
    except OSError as exc:
        raise ExecutorError(f'no Ray cluster at {address}: {exc.strerror or exc}') from exc


def _reason(exc: BaseException) -> str:
    """The last line of an exception's text (Ray's errors end with the cause)."""
    lines = [x.strip() for x in str(exc).splitlines() if x.strip()]
    return lines[-1] if lines else type(exc).__name__


EXECUTORS = {'local': LocalExecutor, 'ray': RayExecutor}


def make_executor(name: str, workers: Optional[int] = None,
                  warm: Optional[Callable[[], None]] = None,
                  address: Optional[str] = None) -> Any:
    """The executor ``name`` of EXECUTORS: local with ``workers`` processes (None: this
    machine's cores) and ``warm``; ray at ``address`` with ``workers`` as RayExecutor's.
    ValueError for an unknown name or an address without ray; ExecutorError as the executors
    raise it."""
    if name not in EXECUTORS:
        raise ValueError(f'executor must be one of {", ".join(EXECUTORS)} (got {name!r})')
    if name == 'local':
        if address is not None:
            raise ValueError('a Ray address needs the ray executor')
        return LocalExecutor(workers or os.cpu_count() or 1, warm=warm)
    return RayExecutor(workers, warm=warm, address=address)
