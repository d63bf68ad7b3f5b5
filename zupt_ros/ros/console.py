"""The command-line frame of the rclpy console scripts (``zupt_node``, ``zupt_monitor``).

One set of rules (`run`): ``-h`` / ``--help`` prints the usage and exits 0; an argument before
``--ros-args`` is refused with one line, exit 2 (ROS arguments go after ``--ros-args``); a
``check`` of the arguments (e.g. the parameter files' rules) that returns a message, an rcl
argument error, or an error of the kinds ``errors`` while the node is built or spins: one line
``<prog>: <message>`` on stderr, exit 2; Ctrl-C, SIGINT or SIGTERM (also while the node is being
built): a clean exit 0; any other failure keeps its traceback.
"""

from __future__ import annotations

import sys

import rclpy
from rclpy.executors import ExternalShutdownException


def user_arguments(args) -> list:
    """The arguments before ``--ros-args`` (``args[0]`` is the program)."""
    return args[1:args.index('--ros-args')] if '--ros-args' in args else args[1:]


def run(prog: str, usage: str, argv, make_node, spin, errors=(), check=None) -> int:
    """Run a console script: ``argv`` (None: ``sys.argv``), ``make_node()`` builds the node once
    rclpy is initialised, ``spin(node)`` runs it until shutdown; ``errors``: exception types
    reported as one line with exit 2; ``check(args)``: None, or a message refusing the
    arguments before rclpy starts. Returns the exit code."""
    args = list(sys.argv if argv is None else argv)
    user_args = user_arguments(args)
    if '-h' in user_args or '--help' in user_args:
        print(usage)
        return 0
    if user_args:
        print(f'{prog}: unexpected argument {user_args[0]!r} (ROS arguments go after '
              '--ros-args; see --help)', file=sys.stderr)
        return 2
    message = None if check is None else check(args)
    if message is not None:
        print(f'{prog}: {message}', file=sys.stderr)
        return 2
    try:
        rclpy.init(args=args)
    except Exception as exc:  # rcl argument errors: one line, exit 2
        print(f'{prog}: cannot start: {_first_line(exc)}', file=sys.stderr)
        return 2
    node = None
    try:
        node = make_node()
        spin(node)
    except tuple(errors) as exc:
        print(f'{prog}: {_first_line(exc)}', file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass  # Ctrl-C / SIGINT / SIGTERM: a clean exit
    except Exception:
        if rclpy.ok():
            raise  # a genuine failure: keep its traceback
        # SIGINT / SIGTERM arrived while the node was being built: rclpy's handler shut the
        # context down under it, which surfaces as an RCLError. Still a clean exit.
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _first_line(exc: BaseException) -> str:
    text = str(exc)
    return text.splitlines()[0] if text else type(exc).__name__
