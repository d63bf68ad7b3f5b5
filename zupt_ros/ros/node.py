"""``zupt_node``: the live ROS 2 adapter over `zupt_ros.core.pipeline.Navigator` (rclpy, Jazzy).

Interface (names relative to the node; ENU world frame ``node.world_frame``, REP-103/105):

- subscribes ``imu`` (sensor_msgs/msg/Imu, best effort as ``qos_profile_sensor_data`` but with
  a queue of `IMU_QUEUE_DEPTH` messages). Angular velocity (rad/s) and linear acceleration
  (specific force, m/s^2) in the sensor frame; the orientation field is ignored. Integration uses
  the header stamps, never the arrival time, so a bag replayed at any speed gives the same track.
- publishes, once aligned, ``~/pose`` (geometry_msgs/PoseWithCovarianceStamped, 6x6 covariance
  with the attitude/position cross terms), ``~/odom`` (nav_msgs/Odometry; the twist is expressed
  in the sensor frame ``node.base_frame``, REP-105 child frame, with its first-order covariance
  from the filter's velocity and attitude covariance), ``~/analytic_pose`` (the same pose; its
  horizontal covariance is the paper's eqs. (11)/(12) along/across the walking direction, z and
  rotation blocks from the filter; published only once the gait is estimated), ``~/path``
  (nav_msgs/Path: one pose per footfall, i.e. at each stance onset, the last ``node.path_length``
  kept); ``~/stance`` (std_msgs/Bool: at every change and at every publication tick, also before
  alignment, to help tuning the detector) and ``/diagnostics`` (diagnostic_msgs/DiagnosticArray,
  every ``node.diagnostics_period_s`` of wall time, numeric key-values).
- publication rate: stamp-driven. Pose, odometry, analytic pose and stance go out on the first
  accepted sample at or after each tick of a ``node.publish_rate_hz`` grid in IMU-stamp time,
  so replay faster than real time keeps the same output density; with
  ``node.publish_on_stance`` also at each stance onset. Output header stamps are the stamp of the
  IMU message that produced them.
- services: ``~/reset`` (std_srvs/srv/Trigger) re-initialises: navigation restarts from the
  origin at the next rest with the current parameters (and the IMU frame_id is learnt again).
  Heading: ROS has no standard float service, so ``alignment.initial_yaw_deg`` is a runtime
  parameter: set it (``ros2 param set /zupt_node alignment.initial_yaw_deg 90.0``), then call
  ``~/reset``; the next alignment uses it. The same holds for every numerical parameter (imu.*,
  detector.*, zupt.*, alignment.*, input.*): it applies at the next reset, or at once while the
  navigator has not aligned yet. ``node.*`` parameters apply at once.
- parameters: every key of `zupt_ros.core.config.parameter_schema` (config/zupt.yaml), with its
  description, unit, range (FloatingPointRange / IntegerRange) and read-only flag. A bad value in
  a params file makes ``zupt_node`` print one line and exit with code 2; at run time
  ``set_parameters`` answers ``successful=False`` with the reason.

Sample rate: the navigator needs it at construction. With ``input.nominal_rate_hz`` > 0 that value
is used; otherwise the first `RATE_ESTIMATE_SAMPLES` usable messages are buffered, the rate is
1 / median stamp interval, and the buffered samples are then fed in order (nothing is lost).

Bad input is rejected, counted per reason (diagnostics ``rejected_<reason>``) and reported by a
throttled warning: the navigator's reasons (non-finite values, stamps not increasing, saturation;
gaps longer than ``input.max_gap_s`` pause navigation until the next rest) plus the node's own:
``invalid_stamp`` (zero or negative header stamp, nanosec >= 1e9), ``frame_id_changed``
(a message whose frame_id differs from the first one's) and ``rate_unknown`` (samples dropped
because their stamps gave a rate outside `RATE_LIMITS_HZ`). Every received message is counted
exactly once: accepted, rejected (per reason) or still held for the rate estimate. No Imu
message can stop the node: an unexpected exception in the callback is logged, counted
(``internal_errors``) and raises the diagnostics level to ERROR.

Time base: the navigator's time is (stamp - first valid stamp) in integer ns / 1e9, so epoch
stamps keep ns resolution; `Navigator.run` on the same relative times reproduces the node.

Throughput (bench/bench_node.py): the rclpy executor's per-wake-up cost dominates at 800 Hz, so
the node (1) creates its publishers and subscription without the default QoS-event handlers
(each is polled at every wake-up), and (2) takes the IMU messages already queued behind the
current one in the same callback (`IMU_DRAIN_MAX`), which also works off a backlog quickly.
"""

from __future__ import annotations

import gc
import math
import os
import struct
import sys
import time
from collections import deque

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseWithCovarianceStamped
from nav_msgs.msg import Odometry, Path
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Imu
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from zupt_ros.core.analytic import cep50_m
from zupt_ros.core.config import SECTIONS, ConfigError, NavConfig, parameter_schema
from zupt_ros.core.pipeline import REJECTION_REASONS, Navigator
from zupt_ros.io.bagio import decode_imu_cdr
from zupt_ros.ros import frames

NODE_NAME = 'zupt_node'
#: Messages buffered to estimate the sample rate when input.nominal_rate_hz is 0.
RATE_ESTIMATE_SAMPLES = 20
#: IMU subscription queue: best effort / volatile like qos_profile_sensor_data, but 200 deep
#: (0.25 s at 800 Hz) so that a slow callback (a path publication) does not drop samples.
IMU_QUEUE_DEPTH = 200
#: History depth of ~/pose, ~/odom, ~/analytic_pose and ~/stance.
OUTPUT_DEPTH = 200
#: At most this many queued IMU messages are taken in one callback (see `ZuptNode._on_imu`).
IMU_DRAIN_MAX = 100
#: Plausible sample rates (Hz); an estimate outside them (garbage stamps) is discarded.
RATE_LIMITS_HZ = (1.0, 10000.0)
#: Rejection reasons the node adds to the navigator's.
NODE_REJECTION_REASONS = ('invalid_stamp', 'frame_id_changed', 'rate_unknown')
ALL_REJECTION_REASONS = REJECTION_REASONS + NODE_REJECTION_REASONS
#: Diagnostics thresholds.
RATIO_WARN = 3.0  # filter sigma / analytic sigma
RATE_LOW_FRACTION = 0.9  # measured / input.nominal_rate_hz
NO_STANCE_WARN_S = 10.0  # IMU-stamp time without a stance while aligned
INPUT_STALE_S = 5.0  # wall time without any IMU message (after the first)
RATE_WINDOW_SAMPLES = 1000  # accepted stamps used for input_rate_hz
_NS_PER_S = 1_000_000_000
_LATENCY_KEEP = 100_000

_PARAM_TYPES = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
                float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING}
_TYPE_WORDS = {bool: 'true or false', int: 'an integer', float: 'a floating-point number '
               '(write 1.0, not 1)', str: 'a string'}


def stamp_to_ns(stamp) -> int:
    """builtin_interfaces/Time -> integer nanoseconds (exact)."""
    return int(stamp.sec) * _NS_PER_S + int(stamp.nanosec)


def ns_to_stamp(ns: int) -> Time:
    """Integer nanoseconds (>= 0) -> builtin_interfaces/Time."""
    return Time(sec=int(ns // _NS_PER_S), nanosec=int(ns % _NS_PER_S))


def relative_time_s(stamp_ns: int, epoch_ns: int) -> float:
    """The navigator's time (s) of a stamp: nanoseconds since the node's epoch (the first valid
    stamp), so float64 keeps ns resolution even for epoch-based stamps."""
    return (stamp_ns - epoch_ns) / 1e9


def parameter_descriptor(key: str, meta: dict) -> ParameterDescriptor:
    """The ROS descriptor of one schema entry: type, description with unit, range, read-only."""
    default = meta['default']
    kind = type(default)
    text = meta['description']
    if meta.get('unit'):
        text += f" [{meta['unit']}]"
    constraints = ''
    choices = meta.get('choices')
    if choices is not None:
        constraints = 'one of: ' + ', '.join(str(c) for c in choices)
    section = key.partition('.')[0]
    if not meta.get('read_only'):
        text += ('; applies at once' if section == 'node'
                 else '; applies at the next ~/reset (at once before the first alignment)')
    d = ParameterDescriptor(name=key, type=_PARAM_TYPES[kind], description=text,
                            read_only=bool(meta.get('read_only')),
                            additional_constraints=constraints)
    lo, hi = meta.get('min'), meta.get('max')
    if kind is float and (lo is not None or hi is not None):
        d.floating_point_range = [FloatingPointRange(
            from_value=float(-sys.float_info.max if lo is None else lo),
            to_value=float(sys.float_info.max if hi is None else hi), step=0.0)]
    elif kind is int and (lo is not None or hi is not None):
        lo_i = int(-(2**63) if lo is None else lo)
        step = 1
        if choices is not None and len(choices) > 1:
            step = math.gcd(*(int(c) - lo_i for c in choices if int(c) != lo_i))
        d.integer_range = [IntegerRange(from_value=lo_i,
                                        to_value=int(2**63 - 1 if hi is None else hi), step=step)]
    return d


_POSE_RECORD_HEAD = struct.Struct('<iII')  # stamp sec, nanosec, frame id length (with NUL)
_POSE_RECORD_POSE = struct.Struct('<7d')  # position x y z, orientation x y z w


def pose_stamped_cdr_record(stamp_ns: int, frame_id: str, position, orientation_xyzw,
                            phase: int) -> bytes:
    """A geometry_msgs/PoseStamped as little-endian CDR body bytes, starting at an offset
    congruent to ``phase`` (0 or 4) modulo 8 within the message (CDR aligns each double to 8
    from the start of the body): stamp, frame id string, then 7 doubles."""
    name = frame_id.encode('utf-8') + b'\0'
    end = phase + 12 + len(name)
    return b''.join((_POSE_RECORD_HEAD.pack(stamp_ns // _NS_PER_S, stamp_ns % _NS_PER_S,
                                            len(name)),
                     name, b'\0' * (-end % 8),
                     _POSE_RECORD_POSE.pack(*position, *orientation_xyzw)))


def path_cdr(stamp_ns: int, frame_id: str, poses) -> bytes:
    """A serialized nav_msgs/Path (little-endian CDR, as rclpy's serialize_message writes it).

    ``poses``: a sequence of (stamp_ns, frame_id, position (3), orientation xyzw (4), record)
    with ``record`` = `pose_stamped_cdr_record` (..., phase=0). Every pose after the first one
    starts 8-aligned (a pose ends with doubles), so only the first record is re-encoded, for
    the phase that the header's frame id leaves."""
    name = frame_id.encode('utf-8') + b'\0'
    body = [_POSE_RECORD_HEAD.pack(stamp_ns // _NS_PER_S, stamp_ns % _NS_PER_S, len(name)),
            name]
    end = 12 + len(name)
    pad = -end % 4
    body += [b'\0' * pad, struct.pack('<I', len(poses))]
    phase = (end + pad + 4) % 8
    it = iter(poses)
    first = next(it, None)
    if first is not None:
        body.append(first[4] if phase == 0 else pose_stamped_cdr_record(*first[:4], phase=phase))
        body.extend(p[4] for p in it)
    return b'\x00\x01\x00\x00' + b''.join(body)


def _received_ns(info) -> int:
    """The DDS reception time (ns, system clock) from a message-info dict, or 0."""
    try:
        return int(info['received_timestamp'] or 0)
    except (TypeError, KeyError, ValueError):
        return 0


def _fmt(value) -> str:
    """A diagnostics value: integers as such, floats with 9 significant digits, 'nan' if
    unknown."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, int):
        return str(value)
    value = float(value)
    return 'nan' if math.isnan(value) else f'{value:.9g}'


class ZuptNode(Node):
    """rclpy node driving one `Navigator` from ``imu`` messages (see the module docstring)."""

    def __init__(self, **node_kwargs):
        super().__init__(NODE_NAME, **node_kwargs)
        self._schema = parameter_schema()
        try:
            self._flat = self._declare_parameters()
            self.cfg = NavConfig.from_flat(self._flat)  # ConfigError on a cross-field rule
        except ConfigError:
            self.destroy_node()
            raise
        self._apply_node_settings()
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

        # Input state.
        self.rate_hz = None  # sample rate handed to the navigator
        self.epoch_ns = None  # first valid stamp; navigator time is relative to it
        self.navigator = None
        self._pending = []  # (t_s, stamp_ns, gyro, accel) buffered for the rate estimate
        self._pending_last_t = None
        self._frame_id = None
        self.messages_received = 0
        self.samples_accepted = 0
        self.internal_errors = 0
        self._node_rejections = dict.fromkeys(ALL_REJECTION_REASONS, 0)
        self._retired = dict.fromkeys(REJECTION_REASONS + ('gaps', 'realignments'), 0)
        self._rate_stamps = deque(maxlen=RATE_WINDOW_SAMPLES)
        self._latency_ns = deque(maxlen=_LATENCY_KEEP)  # wall time per message
        self._cpu_ns = deque(maxlen=_LATENCY_KEEP)  # CPU time of this thread per message
        # DDS reception of an IMU message -> its ~/pose published (wall clock), per pose
        self._receive_to_pose_ns = deque(maxlen=_LATENCY_KEEP)
        self._receive_to_pose_run_ns = deque(maxlen=_LATENCY_KEEP)  # the same, never cleared
        self._last_arrival = None
        self._drain = True
        self._diag_wall = time.monotonic()
        self._diag_received = 0
        self._diag_errors = 0
        self._diag_rejected = 0
        self._diag_gaps = 0
        self._last_state = None
        self._state_source = None  # a navigator whose last accepted sample is not in _last_state
        self.last_stamp_ns = None
        self.poses_published = 0
        self._reset_navigation_outputs()

        # ROS interface.
        imu_qos = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT,
                             durability=DurabilityPolicy.VOLATILE,
                             history=HistoryPolicy.KEEP_LAST, depth=IMU_QUEUE_DEPTH)
        # No QoS-event handlers: each one is polled by the executor at every wake-up (800 per
        # second), which costs more CPU than the navigation itself. The IMU subscription is
        # best effort, compatible with every publisher; the outputs use the default QoS.
        quiet_sub = SubscriptionEventCallbacks(use_default_callbacks=False)
        # raw: the callback gets the serialized message, decoded by `decode_imu_cdr` in about
        # a microsecond instead of rclpy's ~40 us conversion to a Python Imu object.
        self._imu_sub = self.create_subscription(Imu, 'imu', self._on_imu, imu_qos,
                                                 event_callbacks=quiet_sub, raw=True)

        def publisher(kind, topic, depth):
            return self.create_publisher(
                kind, topic, depth,
                event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))
        # Reliable, volatile; deep enough for a replay faster than real time, where one
        # callback may publish a burst of poses (see IMU_DRAIN_MAX).
        self._pose_pub = publisher(PoseWithCovarianceStamped, '~/pose', OUTPUT_DEPTH)
        self._odom_pub = publisher(Odometry, '~/odom', OUTPUT_DEPTH)
        self._analytic_pub = publisher(PoseWithCovarianceStamped, '~/analytic_pose',
                                       OUTPUT_DEPTH)
        self._stance_pub = publisher(Bool, '~/stance', OUTPUT_DEPTH)
        self._path_pub = publisher(Path, '~/path', 10)
        self._diag_pub = publisher(DiagnosticArray, '/diagnostics', 10)
        self._reset_srv = self.create_service(Trigger, '~/reset', self._on_reset)
        self._diag_timer = self.create_timer(self.cfg.node.diagnostics_period_s,
                                             self.publish_diagnostics)
        rate = self.cfg.input.nominal_rate_hz
        self.get_logger().info(
            f'listening on {self._imu_sub.topic_name}; world frame {self.cfg.node.world_frame} '
            f'(ENU), sample rate '
            + (f'{rate:g} Hz (input.nominal_rate_hz)' if rate > 0 else
               f'from the first {RATE_ESTIMATE_SAMPLES} stamps'))

    # -- parameters ---------------------------------------------------------------------------
    def _declare_parameters(self) -> dict:
        overrides = getattr(self, '_parameter_overrides', {}) or {}
        unknown = sorted(k for k in overrides
                         if k.partition('.')[0] in SECTIONS and k not in self._schema)
        if unknown:
            raise ConfigError(f'unknown parameter {unknown[0]!r} (see config/zupt.yaml for the '
                              'known keys)')
        values = {}
        for key, meta in self._schema.items():
            try:
                param = self.declare_parameter(key, meta['default'],
                                               parameter_descriptor(key, meta))
            except InvalidParameterValueException:
                value = overrides[key].value if key in overrides else None
                unit = f" {meta['unit']}" if meta.get('unit') else ''
                if meta.get('choices') is not None and type(meta['default']) is int:
                    allowed = 'one of ' + ', '.join(str(c) for c in meta['choices'])
                else:
                    allowed = f"within [{meta.get('min')}, {meta.get('max')}]{unit}"
                raise ConfigError(f'parameter {key} = {value!r}{unit} is out of range: must be '
                                  f'{allowed}') from None
            except InvalidParameterTypeException:
                value = overrides[key].value if key in overrides else None
                raise ConfigError(f'parameter {key} = {value!r} has the wrong type: must be '
                                  f"{_TYPE_WORDS[type(meta['default'])]}") from None
            values[key] = param.value
        return values

    def _validate_parameters(self, params) -> SetParametersResult:
        """on-set callback: ROS has checked type, range and read-only; check the rest (choices,
        finiteness, cross-field rules) by building the NavConfig."""
        values = dict(self._flat)
        for p in params:
            if p.name in self._schema:
                values[p.name] = p.value
        try:
            NavConfig.from_flat(values)
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, params) -> None:
        """post-set callback: node.* at once; numerical keys at the next reset (or now, when
        the navigator has not aligned yet)."""
        changed = [p.name for p in params if p.name in self._schema
                   and self._flat.get(p.name) != p.value]
        for p in params:
            if p.name in self._schema:
                self._flat[p.name] = p.value
        if not changed:
            return
        self.cfg = NavConfig.from_flat(self._flat)
        old_period = getattr(self, '_diag_period_s', None)
        self._apply_node_settings()
        if old_period is not None and self._diag_period_s != old_period:
            self._diag_timer.cancel()
            self.destroy_timer(self._diag_timer)
            self._diag_timer = self.create_timer(self._diag_period_s, self.publish_diagnostics)
        core = [k for k in changed if not k.startswith('node.')]
        if core:
            if self.navigator is not None and not self._ever_aligned:
                self._replace_navigator()
                when = 'now (not aligned yet)'
            elif self.navigator is None:
                when = 'now (no samples yet)'
            else:
                when = 'at the next ~/reset'
            self.get_logger().info(f"parameters {', '.join(core)} take effect {when}")

    def _apply_node_settings(self) -> None:
        n = self.cfg.node
        self._publish_period_ns = max(1, round(_NS_PER_S / n.publish_rate_hz))
        self._publish_on_stance = n.publish_on_stance
        self._diag_period_s = n.diagnostics_period_s
        old = getattr(self, '_path', None)
        self._path = deque(old or (), maxlen=n.path_length)
        self._next_publish_ns = None

    # -- input --------------------------------------------------------------------------------
    def _on_imu(self, msg, info) -> None:
        """Subscription callback: this message, then any already queued behind it (up to
        `IMU_DRAIN_MAX`), so a backlog after a stall is worked off without one executor
        wake-up per message."""
        self._process(msg, _received_ns(info))
        self.take_queued_imu(IMU_DRAIN_MAX)

    def take_queued_imu(self, limit: int = IMU_DRAIN_MAX) -> int:
        """Process up to ``limit`` IMU messages waiting in the subscription queue (the
        executor-free path of `spin`); returns how many were taken."""
        taken = 0
        while taken < limit:
            got = self._take_queued()
            if got is None:
                break
            self._process(got[0], _received_ns(got[1]))
            taken += 1
        return taken

    def _take_queued(self):
        """The next queued (Imu message, message info dict) or None. Uses the subscription
        handle the way rclpy's executor does (not public API); disabled for good if that ever
        fails."""
        if not self._drain:
            return None
        sub = self._imu_sub
        try:
            with sub.handle:
                got = sub.handle.take_message(sub.msg_type, sub.raw)
        except Exception as exc:  # an rclpy without this internal API: no draining
            self._drain = False
            self.get_logger().info(f'queued-message draining disabled ({exc!r})')
            return None
        return got

    def _process(self, msg, received_ns: int = 0) -> None:
        """Handle one message; ``received_ns``: its DDS reception time (system clock, ns; 0 if
        the middleware did not say), for the receive-to-publish latency."""
        poses = self.poses_published
        start = time.perf_counter_ns()
        start_cpu = time.thread_time_ns()
        self.messages_received += 1
        self._last_arrival = time.monotonic()
        try:
            self._handle(msg)
        except Exception as exc:  # one bad message must never stop the node
            self.internal_errors += 1
            self.get_logger().error(
                f'internal error on an IMU message ({type(exc).__name__}: {exc}); sample '
                f'skipped, {self.internal_errors} so far', throttle_duration_sec=5.0)
        self._latency_ns.append(time.perf_counter_ns() - start)
        self._cpu_ns.append(time.thread_time_ns() - start_cpu)
        if received_ns and self.poses_published != poses:
            latency = time.time_ns() - received_ns
            self._receive_to_pose_ns.append(latency)
            self._receive_to_pose_run_ns.append(latency)

    def _handle(self, msg) -> None:
        """One message: serialized CDR bytes (the subscription is raw) or an Imu object."""
        raw = isinstance(msg, (bytes, bytearray, memoryview))
        fields = decode_imu_cdr(msg) if raw else None
        if fields is None:
            if raw:  # not the plain little-endian layout: let rclpy decode it
                msg = deserialize_message(bytes(msg), Imu)
            stamp, w, a = msg.header.stamp, msg.angular_velocity, msg.linear_acceleration
            fields = (stamp.sec, stamp.nanosec, msg.header.frame_id, (w.x, w.y, w.z),
                      (a.x, a.y, a.z))
        sec, nanosec, frame_id, gyro, accel = fields
        if sec < 0 or nanosec >= _NS_PER_S or (sec == 0 and nanosec == 0):
            self._reject_node('invalid_stamp', f'header stamp {sec}.{nanosec:09d} '
                              '(zero, negative or nanosec >= 1e9; does the driver stamp?)')
            return
        if self._frame_id is None:
            self._frame_id = frame_id
        elif frame_id != self._frame_id:
            self._reject_node('frame_id_changed',
                              f'frame_id {frame_id!r} differs from the stream\'s '
                              f'{self._frame_id!r} (call ~/reset to switch sensors)')
            return
        ns = sec * _NS_PER_S + nanosec
        if self.epoch_ns is None:
            self.epoch_ns = ns
        t = relative_time_s(ns, self.epoch_ns)
        if self.navigator is None:
            self._buffer(t, ns, gyro, accel)
        else:
            self._push(t, ns, gyro, accel)

    def _buffer(self, t, ns, gyro, accel) -> None:
        """Hold samples until the rate is known, then build the navigator and feed them."""
        if not all(map(math.isfinite, gyro + accel)):
            self._reject_node('non_finite', 'NaN or inf in angular velocity or acceleration')
            return
        if self._pending_last_t is not None and t <= self._pending_last_t:
            self._reject_node('time_not_increasing', f'stamp {t:.9f} s not after the previous '
                              f'{self._pending_last_t:.9f} s (relative to the first stamp)')
            return
        self._pending.append((t, ns, gyro, accel))
        self._pending_last_t = t
        nominal = self.cfg.input.nominal_rate_hz
        if nominal > 0:
            self.rate_hz = nominal
        elif len(self._pending) >= RATE_ESTIMATE_SAMPLES:
            dt = np.diff([p[0] for p in self._pending])
            rate = float(1.0 / np.median(dt))
            lo, hi = RATE_LIMITS_HZ
            if not lo <= rate <= hi:
                n = len(self._pending)
                self._pending, self._pending_last_t = [], None
                self._node_rejections['rate_unknown'] += n
                self._warn_rejected('rate_unknown', None, f'{n} samples dropped: their stamps '
                                    f'give {rate:.3g} Hz, outside [{lo:g}, {hi:g}] Hz')
                return
            self.rate_hz = rate
            self.get_logger().info(f'sample rate {self.rate_hz:.6g} Hz (median of the first '
                                   f'{len(self._pending)} stamps)')
        else:
            return
        self.navigator = Navigator(self.cfg, rate_hz=self.rate_hz)
        pending, self._pending, self._pending_last_t = self._pending, [], None
        for sample in pending:
            self._push(*sample)

    def _push(self, t, ns, gyro, accel) -> None:
        nav = self.navigator
        gaps = nav.gaps
        rejection = nav.feed(t, gyro, accel)
        if rejection is not None:
            self._warn_rejected(rejection, t)
            return
        self.samples_accepted += 1
        self._state_source = nav  # `last_state` is built from it when read
        self.last_stamp_ns = ns
        self._rate_stamps.append(t)
        if nav.gaps != gaps:
            self.get_logger().warn(
                f'gap in IMU stamps before t = {t:.3f} s (longer than input.max_gap_s = '
                f'{nav.cfg.input.max_gap_s:g} s): navigation paused until the next rest; '
                f'{self.gaps} gap(s) so far', throttle_duration_sec=5.0)
        stance = nav.stance
        onset = stance and not self._prev_stance
        stance_changed = stance != self._prev_stance
        self._prev_stance = stance
        if stance:
            self._last_stance_t = t
        tick = self._next_publish_ns is None or ns >= self._next_publish_ns
        if tick:
            period = self._publish_period_ns
            if self._next_publish_ns is None:
                self._next_publish_ns = ns + period
            else:
                self._next_publish_ns += ((ns - self._next_publish_ns) // period + 1) * period
        if tick or stance_changed:
            self._stance_pub.publish(Bool(data=bool(stance)))
        if not nav.aligned:
            self._was_aligned = False
            return
        if not self._ever_aligned:
            self._ever_aligned = True
            self._last_stance_t = t
            self.get_logger().info(f'aligned at t = {t:.3f} s; publishing')
        first_since_alignment = not self._was_aligned
        self._was_aligned = True
        if tick or first_since_alignment or (onset and self._publish_on_stance):
            self._publish_navigation(self.last_state, ns, gyro)
        if onset or first_since_alignment:
            self._append_path(self.last_state, ns)

    def _reject_node(self, reason: str, detail: str) -> None:
        self._node_rejections[reason] += 1
        self._warn_rejected(reason, None, detail)

    def _warn_rejected(self, reason: str, t, detail: str | None = None) -> None:
        if detail is None:
            detail = {'non_finite': 'NaN or inf in angular velocity or acceleration',
                      'time_not_increasing': 'stamp not after the previous accepted one',
                      'saturated': 'a value at or beyond imu.gyro_range_rad_s / '
                                   'imu.accel_range_m_s2'}.get(reason, reason)
            if t is not None:
                detail += f' (t = {t:.6f} s)'
        totals = ', '.join(f'{k} {v}' for k, v in self.rejection_counts().items() if v)
        self.get_logger().warn(f'rejected IMU message: {reason}: {detail}; totals: {totals}',
                               throttle_duration_sec=5.0)

    # -- output -------------------------------------------------------------------------------
    def _pose_parts(self, state):
        position = frames.ned_to_enu_vector(state.position_m)
        q = frames.c_bn_to_enu_quaternion_xyzw(state.attitude_dcm)
        cov = frames.pose_covariance_enu(state.covariance)
        return position, q, cov

    @staticmethod
    def _fill_pose(pose, position, q) -> None:
        pose.position.x, pose.position.y, pose.position.z = (float(c) for c in position)
        o = pose.orientation
        o.x, o.y, o.z, o.w = (float(c) for c in q)

    def _publish_navigation(self, state, ns, gyro) -> None:
        """~/pose, ~/odom and (once the gait is known) ~/analytic_pose for one sample."""
        position, q, cov = self._pose_parts(state)
        stamp = ns_to_stamp(ns)
        world = self.cfg.node.world_frame

        pose = PoseWithCovarianceStamped()
        pose.header.stamp = stamp
        pose.header.frame_id = world
        self._fill_pose(pose.pose.pose, position, q)
        pose.pose.covariance = cov.ravel()
        self._pose_pub.publish(pose)
        self.poses_published += 1

        odom = Odometry()
        odom.header = pose.header
        odom.child_frame_id = self.cfg.node.base_frame
        odom.pose = pose.pose
        v_body = frames.body_velocity(state.attitude_dcm, state.velocity_mps)
        bias = self.navigator.ekf.bg
        tw = odom.twist.twist
        tw.linear.x, tw.linear.y, tw.linear.z = (float(c) for c in v_body)
        tw.angular.x, tw.angular.y, tw.angular.z = (float(gyro[i] - bias[i]) for i in range(3))
        # Per-sample white gyro noise of the navigator's own configuration (rad^2/s^2).
        gyro_var = self.navigator.cfg.imu.arw_rad_per_sqrt_s**2 * self.rate_hz
        odom.twist.covariance = frames.twist_covariance_body(
            state.covariance, state.attitude_dcm, state.velocity_mps, gyro_var).ravel()
        self._odom_pub.publish(odom)

        a_par, a_perp = state.sigma_par_analytic_m, state.sigma_perp_analytic_m
        if math.isfinite(a_par) and math.isfinite(a_perp):
            analytic = PoseWithCovarianceStamped()
            analytic.header = pose.header
            analytic.pose.pose = pose.pose.pose
            analytic.pose.covariance = frames.analytic_pose_covariance_enu(
                cov, a_par, a_perp, state.walking_direction_ne).ravel()
            self._analytic_pub.publish(analytic)

    def _append_path(self, state, ns) -> None:
        """Add a footfall to ~/path and publish it. The path goes out pre-serialized
        (`path_cdr`): each pose is encoded once, when added, so publishing costs a join rather
        than rclpy's conversion of up to ``node.path_length`` Python messages (milliseconds)."""
        position, q, _ = self._pose_parts(state)
        frame = self.cfg.node.world_frame
        pose = (ns, frame, tuple(float(c) for c in position), tuple(float(c) for c in q))
        self._path.append((*pose, pose_stamped_cdr_record(*pose, phase=0)))
        self._path_pub.publish(path_cdr(ns, frame, self._path))

    @property
    def last_state(self):
        """The navigator's `NavState` after the last accepted sample (None before any, and
        after a reset); built only when read, since most samples are not published."""
        if self._state_source is not None:
            self._last_state = self._state_source.state()
            self._state_source = None
        return self._last_state

    @last_state.setter
    def last_state(self, value) -> None:
        self._last_state, self._state_source = value, None

    # -- counters -----------------------------------------------------------------------------
    @property
    def pending_samples(self) -> int:
        """Samples held for the rate estimate (not yet accepted or rejected)."""
        return len(self._pending)

    def rejection_counts(self) -> dict:
        """Rejected messages per reason since start (across resets)."""
        out = dict(self._node_rejections)
        for k in REJECTION_REASONS:
            out[k] += self._retired[k]
            if self.navigator is not None:
                out[k] += self.navigator.rejections[k]
        return out

    @property
    def gaps(self) -> int:
        return self._retired['gaps'] + (self.navigator.gaps if self.navigator else 0)

    @property
    def realignments(self) -> int:
        return self._retired['realignments'] + (
            self.navigator.realignments if self.navigator else 0)

    # -- reset --------------------------------------------------------------------------------
    def _reset_navigation_outputs(self) -> None:
        self._prev_stance = False
        self._ever_aligned = False
        self._was_aligned = False
        self._last_stance_t = None
        self._next_publish_ns = None
        self._path.clear()

    def _replace_navigator(self) -> None:
        nav = self.navigator
        if nav is not None:
            for k in REJECTION_REASONS:
                self._retired[k] += nav.rejections[k]
            self._retired['gaps'] += nav.gaps
            self._retired['realignments'] += nav.realignments
            self.navigator = Navigator(self.cfg, rate_hz=self.rate_hz)
        self._reset_navigation_outputs()

    def reset(self) -> None:
        """Re-initialise: restart from the origin at the next rest with the current parameters
        (the stream's frame_id is learnt again; counters keep counting)."""
        self._replace_navigator()
        self._frame_id = None
        self.last_state = None

    def _on_reset(self, request, response):
        self.reset()
        response.success = True
        response.message = (f'navigation restarts from the origin at the next rest, heading '
                            f'{self.cfg.alignment.initial_yaw_deg:g} deg')
        self.get_logger().info(f'reset: {response.message}')
        return response

    # -- diagnostics --------------------------------------------------------------------------
    def diagnostic_values(self) -> dict:
        """The numeric diagnostics (NaN where unknown)."""
        nan = math.nan
        st = self.last_state
        aligned = bool(st is not None and st.aligned)
        par = perp = a_par = a_perp = cep = a_cep = nan
        if aligned:
            par, perp = st.sigma_par_m, st.sigma_perp_m
            a_par, a_perp = st.sigma_par_analytic_m, st.sigma_perp_analytic_m
            eig = np.linalg.eigvalsh(st.covariance[6:8, 6:8])
            if np.all(np.isfinite(eig)):
                cep = cep50_m(*np.sqrt(np.maximum(eig, 0.0)))
            if math.isfinite(a_par) and math.isfinite(a_perp):
                a_cep = cep50_m(a_par, a_perp)
        ratios = [f / a for f, a in ((par, a_par), (perp, a_perp))
                  if math.isfinite(f) and math.isfinite(a) and a > 0]
        nav = self.navigator
        gait = nav.gait if nav is not None else None
        stamps = self._rate_stamps
        rate = ((len(stamps) - 1) / (stamps[-1] - stamps[0])
                if len(stamps) > 1 and stamps[-1] > stamps[0] else nan)
        lat = np.array(self._latency_ns, dtype=float) / 1e6
        cpu = np.array(self._cpu_ns, dtype=float) / 1e6
        r2p = np.array(self._receive_to_pose_ns, dtype=float) / 1e6
        r2p_run = np.array(self._receive_to_pose_run_ns, dtype=float) / 1e6
        self._latency_ns.clear()
        self._cpu_ns.clear()
        self._receive_to_pose_ns.clear()
        rejected = self.rejection_counts()
        values = {
            'aligned': aligned,
            'stance': bool(st is not None and st.stance),
            'sigma_parallel_m': par,
            'sigma_perpendicular_m': perp,
            'sigma_parallel_analytic_m': a_par,
            'sigma_perpendicular_analytic_m': a_perp,
            'cep50_m': cep,
            'cep50_analytic_m': a_cep,
            'filter_to_analytic_ratio': max(ratios) if ratios else nan,
            'stride_period_s': gait.stride_period_s if gait else nan,
            'stance_s': gait.stance_s if gait else nan,
            'stance_fraction': gait.stance_fraction if gait else nan,
            'stride_length_m': gait.stride_length_m if gait else nan,
            'mean_speed_mps': gait.mean_speed_mps if gait else nan,
            'strides': gait.strides if gait else 0,
            'input_rate_hz': rate,
            'nominal_rate_hz': self.cfg.input.nominal_rate_hz,
            'navigator_rate_hz': self.rate_hz if self.rate_hz else nan,
            'imu_publishers': self.count_publishers(self._imu_sub.topic_name),
            'messages_received': self.messages_received,
            'samples_accepted': self.samples_accepted,
            'poses_published': self.poses_published,
            'rejected_total': sum(rejected.values()),
            **{f'rejected_{k}': v for k, v in rejected.items()},
            'gaps': self.gaps,
            'realignments': self.realignments,
            'internal_errors': self.internal_errors,
            'processing_latency_p50_ms': float(np.percentile(lat, 50)) if lat.size else nan,
            'processing_latency_p99_ms': float(np.percentile(lat, 99)) if lat.size else nan,
            'processing_latency_max_ms': float(lat.max()) if lat.size else nan,
            'processing_cpu_p50_ms': float(np.percentile(cpu, 50)) if cpu.size else nan,
            'processing_cpu_p99_ms': float(np.percentile(cpu, 99)) if cpu.size else nan,
            'receive_to_publish_p50_ms': float(np.percentile(r2p, 50)) if r2p.size else nan,
            'receive_to_publish_p99_ms': float(np.percentile(r2p, 99)) if r2p.size else nan,
            'receive_to_publish_max_ms': float(r2p.max()) if r2p.size else nan,
            # the same over the whole run (the last 100,000 poses)
            'receive_to_publish_run_p50_ms': (float(np.percentile(r2p_run, 50)) if r2p_run.size
                                              else nan),
            'receive_to_publish_run_p99_ms': (float(np.percentile(r2p_run, 99)) if r2p_run.size
                                              else nan),
            'receive_to_publish_run_poses': int(r2p_run.size),
        }
        if st is not None:
            values['position_east_m'], values['position_north_m'], values['position_up_m'] = (
                float(c) for c in frames.ned_to_enu_vector(st.position_m))
        return values

    def diagnostic_status(self) -> DiagnosticStatus:
        """Level and reasons from the current values (see the thresholds at the module top)."""
        v = self.diagnostic_values()
        errors, warnings = [], []
        now = time.monotonic()
        received = self.messages_received - self._diag_received
        new_errors = self.internal_errors - self._diag_errors
        new_rejected = v['rejected_total'] - self._diag_rejected
        new_gaps = v['gaps'] - self._diag_gaps
        self._diag_received, self._diag_errors = self.messages_received, self.internal_errors
        self._diag_rejected, self._diag_gaps = v['rejected_total'], v['gaps']
        v['receive_rate_hz'] = received / max(now - self._diag_wall, 1e-9)
        self._diag_wall = now
        if new_errors:
            errors.append(f'{new_errors} internal error(s) on IMU messages')
        if self._last_arrival is None:
            warnings.append(f'no IMU messages received yet on {self._imu_sub.topic_name} '
                            f"({v['imu_publishers']} publisher(s))")
        elif now - self._last_arrival > INPUT_STALE_S:
            errors.append(f'no IMU message for {now - self._last_arrival:.0f} s')
        st = self.last_state
        if st is not None and not np.all(np.isfinite(st.covariance)):
            errors.append('filter covariance is not finite')
        if self._last_arrival is not None and not v['aligned']:
            warnings.append('not aligned: waiting for rest' if self.rate_hz else
                            'not aligned: estimating the sample rate')
        ratio = v['filter_to_analytic_ratio']
        if math.isfinite(ratio) and ratio > RATIO_WARN:
            warnings.append(f'filter sigma exceeds analytic bound by {ratio:.1f}x')
        nominal = self.cfg.input.nominal_rate_hz
        rate = v['input_rate_hz']
        if nominal > 0 and math.isfinite(rate) and rate < RATE_LOW_FRACTION * nominal:
            warnings.append(f'input rate below configured ({rate:.1f} Hz < {nominal:g} Hz)')
        if (v['aligned'] and self._last_stance_t is not None
                and st.t_s - self._last_stance_t > NO_STANCE_WARN_S):
            warnings.append(f'no stance for {st.t_s - self._last_stance_t:.0f} s')
        if new_rejected:
            warnings.append(f'{new_rejected} IMU message(s) rejected')
        if new_gaps:
            warnings.append(f'{new_gaps} gap(s) in IMU stamps')
        level = (DiagnosticStatus.ERROR if errors else
                 DiagnosticStatus.WARN if warnings else DiagnosticStatus.OK)
        status = DiagnosticStatus()
        status.level = level
        status.name = f'{self.get_name()}: navigation'
        status.hardware_id = self._frame_id or ''
        status.message = '; '.join(errors + warnings) or 'navigating'
        status.values = [KeyValue(key=k, value=_fmt(x)) for k, x in v.items()]
        return status

    def publish_diagnostics(self) -> None:
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [self.diagnostic_status()]
        self._diag_pub.publish(arr)


# -- spinning ---------------------------------------------------------------------------------
#: Longest wait of `spin`'s IMU-only loop before the full executor looks at services, timers and
#: parameter requests (s); they are answered at most this late.
HOUSEKEEPING_PERIOD_S = 0.02
#: Longest time one housekeeping round keeps running ready callbacks (s).
HOUSEKEEPING_BUDGET_S = 0.005


def spin(node: ZuptNode) -> None:
    """Spin the node until shutdown, with a cheap path for the 800 Hz IMU stream.

    rclpy's executor rebuilds its wait set from every entity of the node at each wake-up (nine
    services, a timer, guard conditions), which at 800 messages/s costs more CPU than the
    navigation. Here a wait set holding only the IMU subscription and a SIGINT guard is waited
    on, and every queued message is taken when it fires; every `HOUSEKEEPING_PERIOD_S` a
    single-threaded executor runs whatever else is ready (services, timers, parameter
    requests), for at most `HOUSEKEEPING_BUDGET_S`. The wait set and the message take are the
    calls rclpy's executor itself makes (rclpy internals, not public API): should any of them
    fail, the node logs it once and falls back to ``executor.spin()``.
    """
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    from rclpy.signals import SignalHandlerGuardCondition

    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    # Everything built so far (modules, message classes, the node) lives as long as the
    # process: keep it out of the cyclic collector's full passes, which otherwise stall the IMU
    # loop for tens of milliseconds now and then.
    gc.freeze()
    context = node.context
    period_ns = int(HOUSEKEEPING_PERIOD_S * 1e9)
    budget_ns = int(HOUSEKEEPING_BUDGET_S * 1e9)
    sigint = None
    try:
        try:
            sigint = SignalHandlerGuardCondition(context)
            wait_set = _rclpy.WaitSet(1, 1, 0, 0, 0, 0, context.handle)
            sub = node._imu_sub
        except Exception as exc:  # noqa: BLE001 - an rclpy without these internals
            node.get_logger().info(f'IMU fast path unavailable ({exc!r}); using the executor')
            executor.spin()
            return
        next_housekeeping = time.monotonic_ns()
        while context.ok():
            now = time.monotonic_ns()
            if now >= next_housekeeping:
                _run_ready_callbacks(executor, now + budget_ns)
                next_housekeeping = time.monotonic_ns() + period_ns
                continue
            try:
                with sub.handle, sigint.handle, context.handle:
                    wait_set.clear_entities()
                    wait_set.add_subscription(sub.handle)
                    wait_set.add_guard_condition(sigint.handle)
                    wait_set.wait(next_housekeeping - now)
                    ready = bool(wait_set.get_ready_entities('subscription'))
            except Exception as exc:  # noqa: BLE001
                if not context.ok():
                    break
                node.get_logger().info(f'IMU fast path failed ({exc!r}); using the executor')
                executor.spin()
                return
            if ready and not node.take_queued_imu() and not node._drain:
                node.get_logger().info('IMU fast path cannot take messages; using the executor')
                executor.spin()
                return
    finally:
        if sigint is not None:
            sigint.destroy()
        executor.shutdown(timeout_sec=0.0)


def _run_ready_callbacks(executor, deadline_ns: int) -> None:
    """Execute the executor's ready callbacks without waiting, until none is left or the
    deadline (time.monotonic_ns) passes; the steps of rclpy's ``spin_once``, repeated."""
    from rclpy.executors import ConditionReachedException, ShutdownException, TimeoutException
    while True:
        try:
            handler, _, _ = executor.wait_for_ready_callbacks(timeout_sec=0.0)
        except (TimeoutException, ShutdownException, ConditionReachedException):
            return
        handler()
        if handler.exception() is not None:
            raise handler.exception()
        if time.monotonic_ns() >= deadline_ns:
            return


# -- command line -----------------------------------------------------------------------------
USAGE = """usage: zupt_node [--ros-args --params-file config/zupt.yaml [-p key:=value ...]
                  [-r imu:=imu/data_raw]]

Foot-mounted ZUPT navigation node: subscribes imu (sensor_msgs/Imu), publishes ~/pose, ~/odom,
~/analytic_pose, ~/stance, ~/path and /diagnostics; services ~/reset. Exit code 2 on a bad
parameter."""


def _params_files(args) -> list:
    out = []
    for i, a in enumerate(args):
        if a == '--params-file' and i + 1 < len(args):
            out.append(args[i + 1])
    return out


def main(argv=None) -> int:
    """Console script ``zupt_node`` (``python -m zupt_ros.ros.node``); returns the exit code."""
    args = list(sys.argv if argv is None else argv)
    user_args = args[1:args.index('--ros-args')] if '--ros-args' in args else args[1:]
    if '-h' in user_args or '--help' in user_args:
        print(USAGE)
        return 0
    if user_args:
        print(f'zupt_node: unexpected argument {user_args[0]!r} (ROS arguments go after '
              '--ros-args; see --help)', file=sys.stderr)
        return 2
    for path in _params_files(args):
        if not os.path.isfile(path):
            print(f'zupt_node: parameters file {path!r} not found', file=sys.stderr)
            return 2
    try:
        rclpy.init(args=args)
    except Exception as exc:  # rcl argument errors: one line, exit 2
        print(f'zupt_node: cannot start: {str(exc).splitlines()[0]}', file=sys.stderr)
        return 2
    node = None
    try:
        node = ZuptNode()
        spin(node)
    except ConfigError as exc:
        print(f'zupt_node: {exc}', file=sys.stderr)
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


if __name__ == '__main__':
    sys.exit(main())
