"""Several tuna nodes in one process on one executor (as rclcpp's component containers do):
the messages between them skip the process boundary and the scheduler's hand-over, and the
graph is the same (names, namespace, parameters, topics, services, QoS).

    python -m tuna_common.compose --ros-args-file ARGS NAME=MODULE:CLASS [NAME=MODULE:CLASS ...]

Each NAME=MODULE:CLASS is one node: MODULE's node CLASS (which takes rclpy.node.Node's keyword
arguments) created with its own command-line arguments, the node name NAME remapped, the
namespace and parameter file the launcher gives every node; the process-wide ROS arguments
are not applied to it (use_global_arguments false), so each node reads only its own. A node
refused at start-up (a parameter, a board it cannot speak to) ends the process with its name,
its reason and exit code 2, as node_main does for one node. Ctrl-C or SIGTERM: every node's
``close()`` (coils off first), then all are destroyed.
"""

import argparse
import functools
import importlib
import sys
from typing import List, Optional, Tuple

from tuna_common.node_main import spin_nodes


def parse_members(items: List[str]) -> List[Tuple[str, str, str]]:
    """'NAME=MODULE:CLASS' -> (name, module, class), each checked for its shape."""
    out = []
    for item in items:
        name, sep, target = item.partition('=')
        module, sep2, cls = target.partition(':')
        if not (sep and sep2 and name and module and cls):
            raise ValueError(f'{item!r}: expected NAME=MODULE:CLASS')
        out.append((name, module, cls))
    return out


def main(argv: Optional[List[str]] = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ros_args: List[str] = []
    if '--ros-args' in argv:   # shared by every node: namespace, parameter file
        i = argv.index('--ros-args')
        argv, ros_args = argv[:i], argv[i + 1:]
    ap = argparse.ArgumentParser(prog='compose', description=__doc__.split('\n\n')[0])
    ap.add_argument('members', nargs='+', metavar='NAME=MODULE:CLASS')
    a = ap.parse_args(argv)
    factories = []
    for name, module, cls in parse_members(a.members):
        node_class = getattr(importlib.import_module(module), cls)
        factories.append((name, functools.partial(
            node_class, cli_args=['--ros-args', *ros_args, '-r', f'__node:={name}'],
            use_global_arguments=False)))
    return spin_nodes(factories, ['compose'])


if __name__ == '__main__':
    raise SystemExit(main())
