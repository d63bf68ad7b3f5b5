"""``zupt_monitor``: the reference downstream covariance monitor as a ROS 2 node (rclpy, Jazzy).

A thin adapter over `zupt_ros.core.monitor.CovarianceMonitor` (pairing, ratios, levels).

- subscribes ``pose_topic`` (default ``/zupt_node/pose``; ``pose_type`` ``pose_with_covariance``
  = geometry_msgs/PoseWithCovarianceStamped, or ``odometry`` = nav_msgs/Odometry, e.g.
  robot_localization's ``odometry/filtered``), ``bound_topic`` (default
  ``/zupt_node/analytic_pose``, PoseWithCovarianceStamped) and ``direction_topic`` (default
  ``/zupt_node/walking_direction``, geometry_msgs/Vector3Stamped), reliable (``qos_reliable``
  false: best effort). The horizontal (x, y) covariance blocks and the direction share one
  world frame (ENU ``odom`` for zupt_node); messages are paired by exact header stamp.
- subscribes ``validity_topic`` (default ``/zupt_node/analytic_validity``,
  diagnostic_msgs/DiagnosticStatus, reliable, transient local; '' = none): while its level is
  not OK the bound's model does not apply (zupt_node's validity flags), so ``bound_valid`` is
  false, the ratio levels are suppressed (OK) and the message says why (its message).
- publishes ``/diagnostics`` every ``diagnostics_period_s`` and at every level change: one
  status named ``zupt_monitor: <pose_topic>``, keys ``sigma_parallel_m``,
  ``sigma_perpendicular_m``, ``bound_parallel_m``, ``bound_perpendicular_m``, ``ratio_parallel``,
  ``ratio_perpendicular``, ``bound_valid`` (then ``stamp_s``, the stamp of that pair, ``pairs``,
  ``dropped_unpaired``, ``rejected``);
  level WARN beyond ``warn_ratio`` (default 3; sigma / bound above it or below its inverse),
  ERROR beyond ``error_ratio`` (default 10), entered after ``min_duration_s`` and left below
  ``hysteresis`` x the threshold; WARN while an input is stale (``stale_timeout_s`` of wall
  time).
- ``~/alarm`` (std_msgs/Bool, reliable, transient local: a late subscriber gets the current
  value): true while the level is WARN or ERROR; published at start and at every change.

A bad parameter makes ``zupt_monitor`` print one line and exit with code 2.
"""

from __future__ import annotations

import sys
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseWithCovarianceStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Bool

from zupt_ros.core.monitor import WARN, CovarianceMonitor, MonitorConfig
from zupt_ros.ros import console
from zupt_ros.ros.diagnostics import format_value

NODE_NAME = 'zupt_monitor'
POSE_TYPES = {'pose_with_covariance': PoseWithCovarianceStamped, 'odometry': Odometry}
INPUT_DEPTH = 200
_NS_PER_S = 1_000_000_000

#: name: (default, description, range or None)
PARAMETERS = {
    'pose_topic': ('/zupt_node/pose', 'the estimator pose watched', None),
    'pose_type': ('pose_with_covariance',
                  'pose_with_covariance (PoseWithCovarianceStamped) or odometry (Odometry)',
                  None),
    'bound_topic': ('/zupt_node/analytic_pose', 'the analytic bound (PoseWithCovarianceStamped)',
                    None),
    'direction_topic': ('/zupt_node/walking_direction',
                        'the walking direction (Vector3Stamped, same frame as the pose)', None),
    'validity_topic': ('/zupt_node/analytic_validity',
                       "whether the bound's model applies (DiagnosticStatus, level OK = yes); "
                       "'' = always", None),
    'warn_ratio': (3.0, 'WARN when sigma / bound is above this or below its inverse',
                   (1.0, 1e6)),
    'error_ratio': (10.0, 'ERROR when sigma / bound is above this or below its inverse',
                    (1.0, 1e6)),
    'hysteresis': (0.8, 'a level is left below this fraction of its threshold', (0.01, 1.0)),
    'min_duration_s': (1.0, 'stamp time a level condition must hold before it changes [s]',
                       (0.0, 3600.0)),
    'stale_timeout_s': (5.0, 'wall time without an input message before WARN [s]',
                        (0.1, 3600.0)),
    'cache_size': (400, 'stamps held while waiting for their partners', (1, 100000)),
    'diagnostics_period_s': (1.0, 'period of the /diagnostics status [s]', (0.01, 3600.0)),
    'qos_reliable': (True, 'reliable input subscriptions (false: best effort)', None),
}


class MonitorNode(Node):
    """rclpy node around a `CovarianceMonitor` (see the module docstring)."""

    def __init__(self, **node_kwargs):
        super().__init__(NODE_NAME, **node_kwargs)
        p = {name: self._declare(name, *spec) for name, spec in PARAMETERS.items()}
        if p['pose_type'] not in POSE_TYPES:
            self.destroy_node()
            raise ValueError(f"pose_type must be one of {', '.join(POSE_TYPES)}, got "
                             f"{p['pose_type']!r}")
        try:
            config = MonitorConfig(
                warn_ratio=float(p['warn_ratio']), error_ratio=float(p['error_ratio']),
                hysteresis=float(p['hysteresis']), min_duration_s=float(p['min_duration_s']),
                stale_timeout_s=float(p['stale_timeout_s']), cache_size=int(p['cache_size']))
        except ValueError:
            self.destroy_node()
            raise
        self.params = p
        self.received = {'pose': 0, 'bound': 0, 'direction': 0}  # messages per input
        self.monitor = CovarianceMonitor(config, start_clock_s=time.monotonic())
        self._names = {'pose': p['pose_topic'], 'bound': p['bound_topic'],
                       'direction': p['direction_topic']}
        qos = QoSProfile(
            reliability=(ReliabilityPolicy.RELIABLE if p['qos_reliable']
                         else ReliabilityPolicy.BEST_EFFORT),
            durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST,
            depth=INPUT_DEPTH)
        self.create_subscription(POSE_TYPES[p['pose_type']], p['pose_topic'], self._on_pose, qos)
        self.create_subscription(PoseWithCovarianceStamped, p['bound_topic'], self._on_bound,
                                 qos)
        self.create_subscription(Vector3Stamped, p['direction_topic'], self._on_direction, qos)
        latched = QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL,
                             history=HistoryPolicy.KEEP_LAST, depth=1)
        self.received['validity'] = 0
        if p['validity_topic']:
            self.create_subscription(DiagnosticStatus, p['validity_topic'], self._on_validity,
                                     latched)
        self._alarm_pub = self.create_publisher(Bool, '~/alarm', latched)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._published_level = None
        self._alarm = None
        self._publish_alarm(False)
        self._timer = self.create_timer(float(p['diagnostics_period_s']),
                                        self.publish_diagnostics)
        self.get_logger().info(
            f"watching {p['pose_topic']} ({p['pose_type']}) against {p['bound_topic']} along "
            f"{p['direction_topic']}; WARN beyond x{config.warn_ratio:g}, ERROR beyond "
            f"x{config.error_ratio:g}")

    def _declare(self, name, default, description, limits):
        kwargs = {'description': description}
        if limits is not None:
            lo, hi = limits
            if isinstance(default, float):
                kwargs['floating_point_range'] = [FloatingPointRange(from_value=lo, to_value=hi)]
            else:
                kwargs['integer_range'] = [IntegerRange(from_value=lo, to_value=hi, step=1)]
        return self.declare_parameter(name, default, ParameterDescriptor(**kwargs)).value

    # -- inputs -------------------------------------------------------------------------------
    @staticmethod
    def _stamp_ns(msg) -> int:
        return int(msg.header.stamp.sec) * _NS_PER_S + int(msg.header.stamp.nanosec)

    def _on_pose(self, msg) -> None:
        self.received['pose'] += 1
        c = msg.pose.covariance
        self._after(self.monitor.add_pose(self._stamp_ns(msg), c[0], c[1], c[7],
                                          clock_s=time.monotonic()))

    def _on_bound(self, msg) -> None:
        self.received['bound'] += 1
        c = msg.pose.covariance
        self._after(self.monitor.add_bound(self._stamp_ns(msg), c[0], c[1], c[7],
                                           clock_s=time.monotonic()))

    def _on_direction(self, msg) -> None:
        self.received['direction'] += 1
        v = msg.vector
        self._after(self.monitor.add_direction(self._stamp_ns(msg), v.x, v.y,
                                               clock_s=time.monotonic()))

    def _on_validity(self, msg) -> None:
        """The bound's model applies while the status level is OK (else: the message why)."""
        self.received['validity'] += 1
        applies = msg.level[0] == 0 if isinstance(msg.level, bytes) else int(msg.level) == 0
        was = self.monitor.level
        self.monitor.set_bound_model(applies, msg.message)
        if self.monitor.level != was:
            self.publish_diagnostics()

    def _after(self, pair) -> None:
        """After a completed pair: publish at once when the level changed."""
        if pair is not None and self.monitor.level != self._published_level:
            self.publish_diagnostics()

    # -- outputs ------------------------------------------------------------------------------
    def _publish_alarm(self, on: bool) -> None:
        if on != self._alarm:
            self._alarm = on
            self._alarm_pub.publish(Bool(data=on))

    def diagnostic_status(self) -> DiagnosticStatus:
        """The status now (changes nothing)."""
        st = self.monitor.status(clock_s=time.monotonic(), names=self._names)
        status = DiagnosticStatus()
        status.level = bytes([st.level])
        status.name = f"{NODE_NAME}: {self.params['pose_topic']}"
        status.message = st.message
        status.values = [KeyValue(key=k, value=self._format(k, v)) for k, v in st.values.items()]
        return status

    def _format(self, key, value) -> str:
        """A diagnostics value; the pair's stamp printed exactly (s, 9 decimals)."""
        ns = self.monitor.last_stamp_ns
        if key == 'stamp_s' and ns is not None:
            return f'{ns // _NS_PER_S}.{ns % _NS_PER_S:09d}'
        return format_value(value)

    def publish_diagnostics(self) -> None:
        status = self.diagnostic_status()
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [status]
        self._diag_pub.publish(arr)
        self._published_level = self.monitor.level
        self._publish_alarm(status.level[0] >= WARN)


# -- command line -----------------------------------------------------------------------------
USAGE = """usage: zupt_monitor [--ros-args [-p pose_topic:=/odometry/filtered]
                     [-p pose_type:=odometry] [-p warn_ratio:=3.0] ...]

Watches an estimator's pose covariance against zupt_node's path-aware analytic bound along and
across the walking direction; publishes /diagnostics (status 'zupt_monitor: <pose_topic>') and
~/alarm (std_msgs/Bool, transient local). Exit code 2 on a bad parameter."""


def main(argv=None) -> int:
    """Console script ``zupt_monitor`` (``python -m zupt_ros.ros.monitor_node``); returns the
    exit code (the rules of `console.run`)."""
    return console.run('zupt_monitor', USAGE, argv, MonitorNode, rclpy.spin,
                       errors=(ValueError, ParameterException))


if __name__ == '__main__':
    sys.exit(main())
