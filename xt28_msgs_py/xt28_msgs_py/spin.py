"""The Jazzy ``main`` of every node of the stack, written once.

``rclpy.init``, build the node, ``spin`` until Ctrl-C or an external shutdown,
then the node's own clean-up, ``destroy_node`` and ``rclpy.try_shutdown`` in
``finally``.  A configuration error the node declares fatal is printed as one
line naming the program and exits with status 2.
"""

from __future__ import annotations

import sys
from collections.abc import Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node


def run_node(
    make_node: Callable[[], Node],
    *,
    args: list[str] | None = None,
    prog: str,
    fatal: tuple[type[BaseException], ...] = (),
    on_exit: Callable[[Node], None] | None = None,
) -> None:
    """Run the node ``make_node()`` builds until shutdown.

    Args:
        make_node: builds the node (after ``rclpy.init``).
        args: command-line arguments for ``rclpy.init`` (``None``: ``sys.argv``).
        prog: the program's name for error messages.
        fatal: exceptions reported as ``prog: message`` with exit status 2 (bad parameters, files).
        on_exit: clean-up before ``destroy_node`` (closing a recording, a simulation).
    """
    rclpy.init(args=args)
    node = None
    try:
        node = make_node()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:  # rclpy can fail inside a take while SIGINT shuts the context down
        if rclpy.ok():
            raise
    except fatal as e:
        print(f"{prog}: {e}", file=sys.stderr)
        sys.exit(2)
    finally:
        if node is not None:
            if on_exit is not None:
                on_exit(node)
            node.destroy_node()
        rclpy.try_shutdown()
