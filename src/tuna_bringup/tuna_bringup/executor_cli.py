"""The --executor and --ray-address flags that `tuna sweep` and `tuna optimize` share, their
refusals, and the executor they open (tuna_sim.executors, the seam of both)."""

import argparse
from typing import Any, Callable, List, Optional


def add_arguments(p: argparse.ArgumentParser, what: str) -> None:
    """--executor local|ray and --ray-address on ``p``; ``what``: 'cells' or 'trials'."""
    from tuna_sim.executors import EXECUTORS
    p.add_argument('--executor', choices=tuple(EXECUTORS), default='local',
                   help=f'where the {what} run: processes of this machine (default) or a Ray '
                   'cluster (Ray: make ray; docs/cluster.md); the results do not depend on it')
    p.add_argument('--ray-address', metavar='HOST:PORT',
                   help='the Ray cluster\'s head, as ray start --head prints it (default: '
                   'RAY_ADDRESS, else a Ray of this process\'s own); needs --executor ray')


def problems(a: argparse.Namespace) -> List[str]:
    """Why the flags are refused ([] if not)."""
    out = []
    if a.workers is not None and a.workers < 1:
        out.append('--workers must be at least 1')
    if a.ray_address is not None and a.executor != 'ray':
        out.append('--ray-address needs --executor ray')
    elif a.ray_address is not None and not a.ray_address.strip():
        out.append('--ray-address must be HOST:PORT')
    return out


def open_executor(a: argparse.Namespace, workers: Optional[int],
                  warm: Optional[Callable[[], None]] = None) -> Any:
    """The executor of the flags (local: ``workers`` processes, ``warm`` first; ray: at
    ``--ray-address``, at most --workers tasks at once); tuna_sim.executors.ExecutorError
    with the reason when it cannot be made."""
    from tuna_sim.executors import make_executor
    if a.executor == 'ray':
        return make_executor('ray', a.workers, address=a.ray_address)
    return make_executor('local', workers, warm=warm)
