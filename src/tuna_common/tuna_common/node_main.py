"""Process entry for tuna nodes: init, spin one node or several on one executor, and a clean
shutdown on Ctrl-C or SIGTERM."""

import sys
from typing import Callable, List, Optional, Sequence, Tuple

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node


def run(make_node: Callable[[], Node], args: Optional[List[str]] = None) -> int:
    """Create the node, spin until shutdown, then call its optional ``close()``.

    A parameter refused at start-up ends the process with its reason and exit code 2; an
    rclpy error raised because the context was shut down under a callback ends it cleanly.
    """
    return spin_nodes([('', make_node)], args if args is not None else sys.argv)


def spin_nodes(factories: Sequence[Tuple[str, Callable[[], Node]]], args: List[str]) -> int:
    """Create each (label, factory)'s node in order, spin them all on one executor until
    shutdown, then call every node's optional ``close()`` (coils off first) and destroy them.

    A node refused at start-up (a parameter, a board it cannot speak to) ends the process with
    its label, its reason and exit code 2; so does a node ending itself with a ValueError.
    """
    rclpy.init(args=args)   # its signal handler ends the spin on Ctrl-C and SIGTERM
    nodes: List[Node] = []
    code = 0
    executor = SingleThreadedExecutor()
    try:
        for label, factory in factories:
            try:
                node = factory()
            except (ValueError, rclpy.exceptions.InvalidParameterValueException) as exc:
                print(f'error: {label}: {exc}' if label else f'error: {exc}', file=sys.stderr)
                return 2
            nodes.append(node)
            executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ValueError as exc:   # a node ending itself with its reason (a refused board)
        print(f'error: {exc}', file=sys.stderr)
        code = 2
    except RuntimeError:
        # A callback that publishes while SIGINT shuts the context down ("publisher's
        # context is invalid"): the node is stopping, not failing.
        if rclpy.ok():
            raise
    finally:
        for node in nodes:
            close = getattr(node, 'close', None)
            if close is not None:
                close()
        executor.shutdown(timeout_sec=1.0)
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
    return code
