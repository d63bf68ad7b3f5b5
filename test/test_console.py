"""Specification of zupt_ros.ros.console: the command-line frame of zupt_node and zupt_monitor.

- ``-h`` / ``--help`` prints the usage, exit 0; an argument before ``--ros-args`` is refused
  with one line, exit 2; neither starts rclpy or builds the node;
- a ``check`` refusing the arguments, an rcl argument error, an error of the ``errors`` kinds
  while the node is built or spins: one line ``<prog>: <first line>``, exit 2;
- Ctrl-C (KeyboardInterrupt) or an external shutdown while spinning: exit 0; any other error
  keeps its traceback; in every case the node is destroyed and rclpy shut down.
(Through the real console scripts: test_node_process.py, test_monitor_node.py.)
"""

import pytest
import rclpy
from rclpy.executors import ExternalShutdownException

from zupt_ros.ros import console

USAGE = 'usage: zupt_test [--ros-args ...]'


class _Made:
    """A real rclpy node factory that remembers what it built."""

    def __init__(self, fail=None):
        self.node, self.fail = None, fail

    def __call__(self):
        if self.fail is not None:
            raise self.fail
        self.node = rclpy.create_node('zupt_console_test')
        return self.node


def _destroyed(node) -> bool:
    try:
        node.get_name()
    except Exception:  # rclpy: InvalidHandle once destroyed
        return True
    return False


def _stderr_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


@pytest.mark.parametrize('flag', ['-h', '--help'])
def test_help_prints_the_usage_and_starts_nothing(capsys, flag):
    made = _Made()
    assert console.run('zupt_test', USAGE, ['zupt_test', flag], made, rclpy.spin) == 0
    assert capsys.readouterr().out.strip() == USAGE
    assert made.node is None and not rclpy.ok()


def test_an_argument_before_ros_args_is_refused_with_one_line(capsys):
    made = _Made()
    rc = console.run('zupt_test', USAGE, ['zupt_test', '--bogus', '--ros-args', '-p', 'a:=1'],
                     made, rclpy.spin)
    assert rc == 2 and made.node is None and not rclpy.ok()
    assert _stderr_line(capsys) == ("zupt_test: unexpected argument '--bogus' (ROS arguments go "
                                    "after --ros-args; see --help)")
    assert console.user_arguments(['p', 'x', '--ros-args', '-p', 'y']) == ['x']
    assert console.user_arguments(['p', '--ros-args', 'x']) == []


def test_a_check_refuses_the_arguments_before_rclpy_starts(capsys):
    made = _Made()
    seen = []

    def check(args):
        seen.append(args)
        return "parameters file 'x.yaml' not found"

    argv = ['zupt_test', '--ros-args', '--params-file', 'x.yaml']
    assert console.run('zupt_test', USAGE, argv, made, rclpy.spin, check=check) == 2
    assert seen == [argv] and made.node is None and not rclpy.ok()
    assert _stderr_line(capsys) == "zupt_test: parameters file 'x.yaml' not found"


def test_an_rcl_argument_error_is_one_line(capsys):
    made = _Made()
    rc = console.run('zupt_test', USAGE, ['zupt_test', '--ros-args', '-p'], made, rclpy.spin)
    assert rc == 2 and made.node is None and not rclpy.ok()
    assert _stderr_line(capsys).startswith('zupt_test: cannot start: ')


def test_a_listed_error_while_building_is_its_first_line_and_exit_2(capsys):
    made = _Made(fail=ValueError('pose_type must be one of a, b\n(details)'))
    rc = console.run('zupt_test', USAGE, ['zupt_test'], made, rclpy.spin, errors=(ValueError,))
    assert rc == 2 and not rclpy.ok()
    assert _stderr_line(capsys) == 'zupt_test: pose_type must be one of a, b'


def test_another_error_keeps_its_traceback_and_still_shuts_down():
    made = _Made(fail=RuntimeError('a genuine failure'))
    with pytest.raises(RuntimeError, match='a genuine failure'):
        console.run('zupt_test', USAGE, ['zupt_test'], made, rclpy.spin, errors=(ValueError,))
    assert not rclpy.ok()


@pytest.mark.parametrize('stop', [KeyboardInterrupt, ExternalShutdownException, None])
def test_ctrl_c_or_a_shutdown_while_spinning_is_a_clean_exit(stop):
    made = _Made()
    spun = []

    def spin(node):
        spun.append(node)
        assert rclpy.ok()
        if stop is not None:
            raise stop()

    assert console.run('zupt_test', USAGE, ['zupt_test'], made, spin) == 0
    assert spun == [made.node] and _destroyed(made.node) and not rclpy.ok()


def test_a_listed_error_while_spinning_destroys_the_node(capsys):
    made = _Made()

    def spin(node):
        raise ValueError('bad parameter at run time')

    assert console.run('zupt_test', USAGE, ['zupt_test'], made, spin,
                       errors=(ValueError,)) == 2
    assert _destroyed(made.node) and not rclpy.ok()
    assert _stderr_line(capsys) == 'zupt_test: bad parameter at run time'
