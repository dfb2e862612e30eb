"""Process entry for a tuna node: init, spin, and a clean shutdown on Ctrl-C or SIGTERM."""

import sys
from typing import Callable, List, Optional

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node


def run(make_node: Callable[[], Node], args: Optional[List[str]] = None) -> int:
    """Create the node, spin until shutdown, then call its optional ``close()``.

    A parameter refused at start-up ends the process with its reason and exit code 2; an
    rclpy error raised because the context was shut down under a callback ends it cleanly.
    """
    rclpy.init(args=args if args is not None else sys.argv)
    node = None
    code = 0
    try:
        node = make_node()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, rclpy.exceptions.InvalidParameterValueException) as exc:
        print(f'error: {exc}', file=sys.stderr)
        code = 2
    except RuntimeError:
        # A callback that publishes while SIGINT shuts the context down ("publisher's
        # context is invalid"): the node is stopping, not failing.
        if rclpy.ok():
            raise
    finally:
        if node is not None:
            close = getattr(node, 'close', None)
            if close is not None:
                close()
            node.destroy_node()
        rclpy.try_shutdown()
    return code
