"""``zupt_node``: the live ROS 2 adapter over `zupt_ros.core.pipeline.Navigator` (rclpy, Jazzy).

Interface (names relative to the node; ENU world frame ``node.world_frame``, REP-103/105):

- subscribes ``imu`` (sensor_msgs/msg/Imu, best effort as ``qos_profile_sensor_data`` but with
  a queue of `IMU_QUEUE_DEPTH` messages; reliable with ``input.reliable``, for a lossless
  replay from a reliable publisher). Angular velocity (rad/s) and linear acceleration
  (specific force, m/s^2) in the sensor frame; the orientation field is ignored. Integration uses
  the header stamps, never the arrival time, so a bag replayed at any speed gives the same track.
- publishes, once aligned, ``~/pose`` (geometry_msgs/PoseWithCovarianceStamped, 6x6 covariance
  with the attitude/position cross terms), ``~/odom`` (nav_msgs/Odometry; the twist is expressed
  in the child frame: ``frames.body`` if set, else the IMU messages' frame_id (REP-105), with
  its first-order covariance from the filter's velocity and attitude covariance),
  ``~/analytic_pose`` (the same pose; its horizontal covariance is the path-aware bound
  (`zupt_ros.core.path_bound`; eqs. (11)/(12) on a straight walk) along/across the walking
  direction, z and rotation blocks from the filter;
  published only once the gait is estimated), ``~/analytic_validity``
  (diagnostic_msgs/DiagnosticStatus, reliable, transient local: whether the bound's model
  applies, level OK, or not, WARN with the raised validity flags in the message (VRW not
  negligible, high ARW, `zupt_ros.core.analytic`) and keys ``analytic_valid``,
  ``analytic_vrw_ratio``, ``analytic_high_arw_ratio``; checked at each new gait estimate
  (before that ~/analytic_pose) and each diagnostics period, published when it changes; what
  zupt_monitor reads to suppress its levels),
  ``~/walking_direction``
  (geometry_msgs/Vector3Stamped: the unit walking direction of the last stride in the world
  frame, ENU; same stamp as ~/pose; the outputs of one stamp go out together, the pose last:
  `output_policy.NAVIGATION_ORDER`), ``~/path``
  (nav_msgs/Path: one pose per footfall, i.e. at each stance onset, the last ``node.path_length``
  kept); ``~/stance`` (std_msgs/Bool: at every change and at every publication tick, also before
  alignment, to help tuning the detector) and ``/diagnostics`` (diagnostic_msgs/DiagnosticArray,
  every ``node.diagnostics_period_s`` of wall time on a steady clock, so also under
  ``use_sim_time`` without ``/clock``; at once when the input goes stale, i.e. no message for
  ``node.stale_timeout_s``), and with ``node.publish_tf`` the transform ``node.world_frame`` ->
  child frame on ``/tf`` with each ``~/pose`` where ``tf2_msgs`` is importable (said once at
  start where it is not).
- what is published when, and what each message holds: `zupt_ros.ros.output_policy` (shared
  with zupt_replay's output bag). Stamp-driven: pose, odometry, analytic pose and stance go out
  on the first accepted sample at or after each tick of a ``node.publish_rate_hz`` grid in
  IMU-stamp time, so replay faster than real time keeps the same output density; with
  ``node.publish_on_stance`` also at each stance onset. Output header stamps are the stamp of
  the IMU message that produced them.
- services: ``~/reset`` (std_srvs/srv/Trigger) re-initialises: navigation restarts from the
  origin at the next rest with the current parameters (and the IMU frame_id is learnt again).
  Heading: ROS has no standard float service, so ``alignment.initial_yaw_deg`` is a runtime
  parameter: set it (``ros2 param set /zupt_node alignment.initial_yaw_deg 90.0``), then call
  ``~/reset``; the next alignment uses it. The same holds for every numerical parameter (imu.*,
  detector.*, zupt.*, alignment.*, input.*): it applies at the next reset, or at once while the
  navigator has not aligned yet. ``node.*`` parameters apply at once.
- parameters: every key of `zupt_ros.core.config.parameter_schema` (config/zupt.yaml), with its
  description, unit, range (FloatingPointRange / IntegerRange) and read-only flag
  (`zupt_ros.ros.parameters`). A bad value in
  a params file makes ``zupt_node`` print one line and exit with code 2; at run time
  ``set_parameters`` answers ``successful=False`` with the reason.

Sample rate: the navigator needs it at construction. With ``input.nominal_rate_hz`` > 0 that value
is used; otherwise the first `RATE_ESTIMATE_SAMPLES` accepted messages are held, the rate is
`estimate_rate_hz` of their stamps, and the held samples are then navigated in order (nothing is
lost).

Input: the node's `InputGate` (`zupt_ros.core.input_gate`, the rules zupt_replay and the
Navigator apply too) rejects and counts per reason (diagnostics ``rejected_<reason>``):
``invalid_stamp``, ``frame_id_changed`` (call ``~/reset`` to switch sensors), ``non_finite``,
``time_not_increasing``, ``time_outlier`` (the 9 samples held until a time jump is confirmed
are navigated then, either way: they start the new line), ``time_jump_start`` (0: kept as a
key), ``beyond_hard_limit`` and ``rate_unknown`` (held
samples dropped because their stamps gave a rate outside `RATE_LIMITS_HZ`, or because the stamps
jumped back while they were held), logged at most once per `REJECTION_LOG_PERIOD_S`. Time
jumps (the gate's rule: 10 consecutive samples beyond max(1 s, 100 periods) that follow each
other) are counted (``time_jumps``); backward, with ``input.reset_on_time_jump`` (default
true), navigation re-initialises as at ``~/reset`` and says so (``time_jump_resets``);
forward, they are a gap.
Several publishers interleaving on the topic (many out-of-order stamps, or an accepted rate
1.5 x the navigator's) raise the diagnostics to ERROR with the reason, counted
(``interleaving_detections``). Samples
at the sensor's full scale are navigated and counted per axis (``clipped_gyro_x`` ...). Gaps
longer than ``input.max_gap_s`` pause navigation until the next rest (the position covariance
grows by what ``input.gap_velocity_bound_mps`` allows and diagnostics say ``degraded`` until
the next stance). Every received message is
counted exactly once: accepted, rejected (per reason) or still held for the rate estimate. No
Imu message can stop the node: an unexpected exception in the callback is logged, counted
(``internal_errors``) and raises the diagnostics level to ERROR. The gate's counters live as long
as the node (a reset restarts the stream, not the counts).

Time base: the gate's: the navigator's time is (stamp - first valid stamp) in integer ns / 1e9,
so epoch stamps keep ns resolution; `Navigator.run` on the same relative times reproduces the
node.

Parts: diagnostics are pure functions of a snapshot (`zupt_ros.ros.diagnostics`), latency
statistics `zupt_ros.ros.latency`, the rclpy internals of the fast IMU path
`zupt_ros.ros.fast_spin`.

Throughput (bench/bench_node.py): the rclpy executor's per-wake-up cost dominates at 800 Hz, so
the node (1) creates its publishers and subscription without the default QoS-event handlers
(each is polled at every wake-up), (2) takes the IMU messages already queued behind the
current one in the same callback (`IMU_DRAIN_MAX`, `fast_spin.MessageTaker`; it stops after a
message that waited less than `DRAIN_FRESH_NS`), which also works off a backlog quickly: from
`BATCH_MIN_MESSAGES` messages on they are navigated as one batch in the compiled kernel
(`ZuptNode._process_batch`; the same outputs to rounding), and (3) between publication ticks
leaves the messages queued and takes them together shortly before the next tick's message is
due (`imu_hold_until_ns`, `HOLD_MARGIN_NS`; ``node.hold_between_ticks``): the tick's message,
which publishes the pose, is still taken as it arrives, while ~/stance and ~/path (published by
the samples in between) go out up to one publication period (20 ms at 50 Hz) later than
without holding; their content is the same. (4) The spin's housekeeping round (timers: a
diagnostics publication takes milliseconds) runs after the next tick's message rather than
while it is due (`imu_tick_due_ns`, `fast_spin.TICK_LATE_NS`): a round in the way was the
longest wait of a pose's message (bench/bench_node.py --trace). Outputs go out pre-serialized
(`zupt_ros.io.cdr`), their records from `frames`' one-sample path
(`output_policy.state_records`).
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections import deque

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseWithCovarianceStamped, Vector3Stamped
from nav_msgs.msg import Odometry, Path
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Imu
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from zupt_ros.core import kernel
from zupt_ros.core.config import (
    ConfigError,
    NavConfig,
    load_parameter_file,
    parameter_schema,
)
from zupt_ros.core.input_gate import (
    RATE_ESTIMATE_SAMPLES,
    RATE_LIMITS_HZ,
    InputGate,
    estimate_rate_hz,
    plausible_rate_hz,
)
from zupt_ros.core.pipeline import Navigator
from zupt_ros.io.cdr import (
    RowEncoder,
    decode_imu_cdr,
    encode_bool_cdr,
    path_cdr,
    pose_stamped_cdr_record,
)
from zupt_ros.ros import console, diagnostics, fast_spin
from zupt_ros.ros.latency import CPU_SAMPLE_EVERY, LatencyStats
from zupt_ros.ros.output_policy import (
    NAVIGATION,
    PATH,
    STANCE,
    PublicationSchedule,
    child_frame_id,
    state_records,
    transform_record,
)
from zupt_ros.ros.parameters import declare_parameters

try:  # any ROS 2 install has tf2_msgs; the PyPI set-up does not
    from geometry_msgs.msg import TransformStamped
    from tf2_msgs.msg import TFMessage
except ImportError:  # pragma: no cover - depends on the installation
    TFMessage = TransformStamped = None

NODE_NAME = 'zupt_node'
#: IMU subscription queue: best effort / volatile like qos_profile_sensor_data, but 200 deep
#: (0.25 s at 800 Hz) so that a slow callback (a path publication) does not drop samples.
IMU_QUEUE_DEPTH = 200
#: History depth of ~/pose, ~/odom, ~/analytic_pose and ~/stance.
OUTPUT_DEPTH = 200
#: At most this many queued IMU messages are taken in one callback (see `ZuptNode._on_imu`).
IMU_DRAIN_MAX = 100
#: A message that waited in the subscription queue less than this (ns, from its DDS reception)
#: says the node keeps up: `take_queued_imu` then stops taking (the next wait fires if another
#: came meanwhile). Half of the 1 ms receive-to-publish budget; at 800 Hz a message is taken
#: ~0.1 ms after reception, so the node makes one take a wake-up instead of two (the second
#: finding the queue empty: ~6 us of rclpy and Fast DDS each time).
DRAIN_FRESH_NS = 500_000
#: Holding (`ZuptNode.imu_hold_until_ns`): between publication ticks the spin may leave IMU
#: messages queued and take them together shortly before the message of the next tick is due,
#: which is then taken on its own as it arrives: one wake-up for the messages in between
#: instead of one each (each wake-up of rclpy + Fast DDS costs ~40 us of CPU here, 3.3 % of a
#: core at 800 Hz; bench/bench_node.py --node bare --wake-period-ms). The hold ends
#: `HOLD_MARGIN_NS` before the predicted reception of the tick's message (its stamp's distance
#: from the last message's, added to that message's reception time): three sample periods at
#: 800 Hz, to take the held messages (~25 us each) and absorb arrival jitter. A tick message
#: that arrived before the hold it waited through was to end, and so waited more than
#: `DRAIN_FRESH_NS`, doubles the margin (up to the publication period: no hold); each one on
#: time takes 1/64 of `HOLD_MARGIN_NS` off again. So a bursty driver or a replay faster than
#: real time turn holding off by themselves (a wait from preemption on a loaded machine, the
#: message arriving after the hold's end, does not count).
#: A hold never exceeds the time half the IMU queue takes to fill at the sample rate, and holds
#: are made only while the stamps of two consecutive tick messages are at most
#: `HOLD_MAX_PACE` times as far apart as their receptions (faster input, a replay, would
#: overflow the queue during a hold predicted at real time).
HOLD_MARGIN_NS = 3_750_000
HOLD_MAX_PACE = 1.2
#: Messages taken together (the one that woke the node and those queued behind it): from this
#: many on they are navigated as one batch (`ZuptNode._process_batch`, the compiled kernel),
#: below one by one, where the batch's per-call set-up costs more than it saves
#: (bench/bench_node.py --batch-cost, thread CPU per message on a loaded machine: one by one
#: 151 - 200 us; batches of 8: 187 - 352, of 16: 131 - 207, of 100: 57 - 107).
BATCH_MIN_MESSAGES = 16
#: A rejected message is logged at most once per this period (wall time, s); it is always
#: counted. The node keeps its own last-logged time: rclpy's throttled logger inspects the
#: caller's frame on every call, which made a rejection cost 8-10x an accepted message.
REJECTION_LOG_PERIOD_S = 5.0
_NS_PER_S = 1_000_000_000
_STANCE_CDR = dict(zip((False, True), encode_bool_cdr((False, True)), strict=True))  # ~/stance
_REJECTION_DETAIL = {
    'non_finite': 'NaN or inf in angular velocity or acceleration',
    'time_not_increasing': 'stamp not after the previous accepted one',
    'beyond_hard_limit': 'a value beyond imu.gyro_hard_limit_rad_s / imu.accel_hard_limit_m_s2',
}


def stamp_to_ns(stamp) -> int:
    """builtin_interfaces/Time -> integer nanoseconds (exact)."""
    return int(stamp.sec) * _NS_PER_S + int(stamp.nanosec)


def ns_to_stamp(ns: int) -> Time:
    """Integer nanoseconds (>= 0) -> builtin_interfaces/Time."""
    return Time(sec=int(ns // _NS_PER_S), nanosec=int(ns % _NS_PER_S))


def _received_ns(info) -> int:
    """The DDS reception time (ns, system clock) from a message-info dict, or 0."""
    try:
        return int(info['received_timestamp'] or 0)
    except (TypeError, KeyError, ValueError):
        return 0


class ZuptNode(Node):
    """rclpy node driving one `Navigator` from ``imu`` messages (see the module docstring)."""

    def __init__(self, **node_kwargs):
        node_kwargs.setdefault('automatically_declare_parameters_from_overrides', True)
        super().__init__(NODE_NAME, **node_kwargs)
        self._schema = parameter_schema()
        try:
            self._flat = self._declare_parameters()
            self.cfg = NavConfig.from_flat(self._flat)  # ConfigError on a cross-field rule
        except ConfigError:
            self.destroy_node()
            raise
        self.schedule = PublicationSchedule(self.cfg.node.publish_rate_hz,
                                            self.cfg.node.publish_on_stance)
        self._apply_node_settings()
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

        # Input state.
        # the input rules and their counters
        self.gate = InputGate(self.cfg.imu, self.cfg.input.reset_on_time_jump)
        self.rate_hz = None  # sample rate handed to the navigator
        self.navigator = None
        self._pending = []  # (t_s, stamp_ns, gyro, accel, clip) held for the rate estimate
        self.messages_received = 0
        self.samples_accepted = 0
        self.internal_errors = 0
        self._retired = dict.fromkeys(('gaps', 'realignments', 'time_jump_resets'), 0)
        self.latency = LatencyStats()
        self.batch_min_messages = BATCH_MIN_MESSAGES  # see `take_queued_imu`
        self.batched_messages = 0  # messages navigated in batches (`_process_batch`)
        self._last_arrival = None
        self._hold_ref = None  # (DDS reception ns, stamp ns) of the last accepted message
        self._hold_margin_ns = HOLD_MARGIN_NS
        self._hold_end_ns = 0  # the end of the last hold offered to `spin` (system clock, ns)
        self._last_tick = None  # (reception ns, stamp ns) of the last message that published
        self._hold_paced = False  # the last two tick messages came at most HOLD_MAX_PACE fast
        self._diag_mark = diagnostics.DiagnosticMark(wall_s=time.monotonic())
        self._reject_logged_s = -math.inf  # time.monotonic() of the last rejection warning
        self._stale_flagged = False  # the stale input has been published already
        self._last_state = None
        self._state_source = None  # a navigator whose last accepted sample is not in _last_state
        self.last_stamp_ns = None
        self.poses_published = 0
        self._reset_navigation_outputs()

        # ROS interface.
        reliability = (ReliabilityPolicy.RELIABLE if self.cfg.input.reliable
                       else ReliabilityPolicy.BEST_EFFORT)
        imu_qos = QoSProfile(reliability=reliability,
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
        self.imu_taker = fast_spin.MessageTaker(self._imu_sub, self.get_logger().info)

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
        self._direction_pub = publisher(Vector3Stamped, '~/walking_direction', OUTPUT_DEPTH)
        self._stance_pub = publisher(Bool, '~/stance', OUTPUT_DEPTH)
        self._path_pub = publisher(Path, '~/path', 10)
        self._diag_pub = publisher(DiagnosticArray, '/diagnostics', 10)
        # The bound's validity flags, at each change: latched, a late monitor gets them.
        self._validity_pub = self.create_publisher(
            DiagnosticStatus, '~/analytic_validity',
            QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL,
                       history=HistoryPolicy.KEEP_LAST, depth=1),
            event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))
        self._validity_sent = None  # (level, flags) last published on ~/analytic_validity
        self._encoders = {}  # (strings, n_doubles) -> RowEncoder of the output messages
        self._reset_srv = self.create_service(Trigger, '~/reset', self._on_reset)
        self._tf_pub = None
        if TFMessage is not None:
            self._tf_pub = publisher(TFMessage, '/tf', 100)
        elif self.cfg.node.publish_tf:
            self.get_logger().info('node.publish_tf: no TF broadcast, tf2_msgs is not '
                                   'importable here (it is in any ROS 2 install)')
        # A steady clock: diagnostics and the stale check also run under use_sim_time when
        # nothing publishes /clock.
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._diag_timer = self.create_timer(self.cfg.node.diagnostics_period_s,
                                             self.publish_diagnostics, clock=self._steady)
        self._health_timer = self.create_timer(self._health_period_s(), self._check_health,
                                               clock=self._steady)
        rate = self.cfg.input.nominal_rate_hz
        self.get_logger().info(
            f'listening on {self._imu_sub.topic_name}; world frame {self.cfg.node.world_frame} '
            f'(ENU), sample rate '
            + (f'{rate:g} Hz (input.nominal_rate_hz)' if rate > 0 else
               f'from the first {RATE_ESTIMATE_SAMPLES} stamps'))
        self.get_logger().info(
            f'filter kernel: {kernel.BACKEND}' + (f' ({kernel.REASON})' if kernel.REASON else '')
            + ' for batch runs and messages taken together (a backlog); single messages take '
            'the Python step')

    @property
    def epoch_ns(self):
        """The first valid stamp (ns), or the stamp it moved to past a bogus first stamp
        (`InputGate` rebase); the navigator's time is relative to it."""
        return self.gate.epoch_ns


    # -- parameters ---------------------------------------------------------------------------
    def _declare_parameters(self) -> dict:
        """Every schema key as a ROS parameter (`parameters.declare_parameters`)."""
        return declare_parameters(self, self._schema)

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
            self._diag_timer = self.create_timer(self._diag_period_s, self.publish_diagnostics,
                                                 clock=self._steady)
        if 'node.stale_timeout_s' in changed:
            self._health_timer.cancel()
            self.destroy_timer(self._health_timer)
            self._health_timer = self.create_timer(self._health_period_s(), self._check_health,
                                                   clock=self._steady)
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
        self.schedule.configure(n.publish_rate_hz, n.publish_on_stance)
        self._publish_period_ns = self.schedule.period_ns
        self._diag_period_s = n.diagnostics_period_s
        old = getattr(self, '_path', None)
        self._path = deque(old or (), maxlen=n.path_length)

    # -- input --------------------------------------------------------------------------------
    def _on_imu(self, msg, info) -> None:
        """Subscription callback: this message and any already queued behind it (up to
        `IMU_DRAIN_MAX`), so a backlog after a stall is worked off without one executor
        wake-up per message (`take_queued_imu`)."""
        self.take_queued_imu(IMU_DRAIN_MAX, (msg, _received_ns(info)))

    def take_queued_imu(self, limit: int = IMU_DRAIN_MAX, first=None) -> int:
        """Process ``first`` ((message, reception ns), if given) and up to ``limit`` IMU
        messages waiting in the subscription queue (the executor-free path of `spin`): one by
        one, or, when at least ``batch_min_messages`` (`BATCH_MIN_MESSAGES`) were taken, the
        navigator exists and the compiled kernel is in use, as one batch (`_process_batch`).
        Taking stops early after a message that waited less than `DRAIN_FRESH_NS` (no backlog;
        the next wait fires for any message behind it). Returns how many were taken from the
        queue."""
        msgs = [] if first is None else [first]
        take = self.imu_taker.take
        taken = 0
        received = first[1] if first is not None else 0
        while taken < limit:
            if received and time.time_ns() - received < DRAIN_FRESH_NS:
                break
            got = take()
            if got is None:
                break
            received = _received_ns(got[1])
            msgs.append((got[0], received))
            taken += 1
        if (len(msgs) >= self.batch_min_messages and self.navigator is not None
                and kernel.available()):
            self._process_batch(msgs)
        else:
            for msg, received_ns in msgs:
                self._process(msg, received_ns)
        return taken

    def _process(self, msg, received_ns: int = 0) -> None:
        """Handle one message; ``received_ns``: its DDS reception time (system clock, ns; 0 if
        the middleware did not say), for the receive-to-publish latency."""
        poses, accepted = self.poses_published, self.samples_accepted
        start = time.perf_counter_ns()
        n = self.messages_received = self.messages_received + 1
        start_cpu = time.thread_time_ns() if n % CPU_SAMPLE_EVERY == 0 else None
        self._last_arrival = time.monotonic()
        waited_ns = time.time_ns() - received_ns if received_ns else 0
        try:
            self._handle(msg)
        except Exception as exc:  # one bad message must never stop the node
            self._internal_error(exc)
        self.latency.record(time.perf_counter_ns() - start,
                            None if start_cpu is None else time.thread_time_ns() - start_cpu)
        if received_ns and self.samples_accepted != accepted:
            self._hold_ref = (received_ns, self.last_stamp_ns)
        if received_ns and self.poses_published != poses:
            self.latency.record_receive_to_publish(time.time_ns() - received_ns)
            self._note_tick_wait(waited_ns, received_ns, self.last_stamp_ns)

    def _process_batch(self, msgs) -> None:
        """Messages taken together ((message, reception ns) each): each through the header
        and sample rules in order, as `_process` does (rejections counted and logged at once),
        the accepted samples queued in the navigator (`Navigator.queue`) and navigated in one
        batch (`Navigator.navigate_queued`), then counted and published in order as
        `_accepted` does one by one: the same outputs, to rounding. The processing time of
        each message is the batch's share (wall and thread CPU time over the messages)."""
        start = time.perf_counter_ns()
        start_cpu = time.thread_time_ns()
        first = self.messages_received
        events = []  # in message order: ('jump', direction, t, rebased), ('held',) (a sample
        # held by a forward jump), ('row', t, ns, gyro, reception ns)
        for msg, received_ns in msgs:
            self.messages_received += 1
            try:
                self._handle(msg, events, received_ns)
            except Exception as exc:  # one bad message must never stop the node
                self._internal_error(exc)
        self._last_arrival = time.monotonic()
        self.batched_messages += len(msgs)
        try:
            self._publish_batch(events, self.navigator.navigate_queued())
        except Exception as exc:
            self._internal_error(exc)
        n = len(msgs)
        wall, cpu = ((time.perf_counter_ns() - start) // n,
                     (time.thread_time_ns() - start_cpu) // n)
        for k in range(first + 1, first + n + 1):
            self.latency.record(wall, cpu if k % CPU_SAMPLE_EVERY == 0 else None)

    def _publish_batch(self, events, res) -> None:
        """Count and publish the rows of a batch (`_process_batch`) in message order."""
        row, prev_aligned = 0, None
        for ev in events:
            if ev[0] == 'jump':
                self._time_jumped(*ev[1:])
                continue
            if ev[0] == 'held':  # navigated (a row) and counted, not published: as one by one
                self.samples_accepted += 1
                row += 1
                continue
            _, t, ns, gyro, received_ns = ev
            poses = self.poses_published
            aligned = bool(res.aligned[row])
            # a gap ends an aligned stretch: warn there (as one by one) or at the last row
            gap_row = (prev_aligned and not aligned) or row == len(res) - 1
            self._accepted(t, ns, gyro, (res, row, gap_row))
            prev_aligned = aligned
            row += 1
            if received_ns and self.poses_published != poses:
                now = time.time_ns()
                self.latency.record_receive_to_publish(now - received_ns)
                self._note_tick_wait(now - received_ns, received_ns, ns)
            if received_ns:
                self._hold_ref = (received_ns, ns)

    def _note_tick_wait(self, waited_ns: int, received_ns: int, stamp_ns) -> None:
        """A pose went out for a message stamped ``stamp_ns``, received at ``received_ns``, that
        waited ``waited_ns`` in the queue (to the start of its handling): the pace of the input
        (`HOLD_MAX_PACE`) and the hold margin (`HOLD_MARGIN_NS`)."""
        last, self._last_tick = self._last_tick, (received_ns, stamp_ns)
        if last is not None and stamp_ns is not None and last[1] is not None:
            self._hold_paced = 0 < stamp_ns - last[1] <= HOLD_MAX_PACE * (received_ns - last[0])
        if waited_ns > DRAIN_FRESH_NS and received_ns < self._hold_end_ns:
            self._hold_margin_ns = min(2 * self._hold_margin_ns, self._publish_period_ns)
        elif self._hold_margin_ns > HOLD_MARGIN_NS:
            self._hold_margin_ns = max(HOLD_MARGIN_NS,
                                       self._hold_margin_ns - HOLD_MARGIN_NS // 64)

    def imu_hold_until_ns(self) -> int:
        """System-clock time (ns) until which `spin` may leave IMU messages queued (see
        `HOLD_MARGIN_NS`): the predicted reception of the next publication tick's message less
        the margin, at most half the IMU queue's filling time after the last message; 0 (do
        not hold) with ``node.hold_between_ticks`` false, before alignment, before a message
        with a DDS reception time, with ``node.publish_on_stance`` (a stance onset publishes a
        pose too), without a known sample rate, or while the input comes faster than its stamps
        say (`HOLD_MAX_PACE`)."""
        ref, nav, nxt = self._hold_ref, self.navigator, self.schedule.next_tick_ns
        if (ref is None or nav is None or nxt is None or not self._ever_aligned
                or not nav.aligned or self.schedule.publish_on_stance or not self.rate_hz
                or not self.cfg.node.hold_between_ticks or not self._hold_paced):
            return 0
        received_ns, stamp_ns = ref
        cap_ns = int(IMU_QUEUE_DEPTH / 2 / self.rate_hz * _NS_PER_S)
        end = received_ns + min(nxt - stamp_ns - self._hold_margin_ns, cap_ns)
        self._hold_end_ns = max(self._hold_end_ns, end)
        return end

    def imu_tick_due_ns(self) -> int:
        """The predicted system-clock reception (ns) of the next publication tick's message
        (as `imu_hold_until_ns` predicts it: the last accepted message's reception plus the
        stamps' distance), or 0 when not predictable (before alignment, before a message with
        a DDS reception time, or while the input comes faster than its stamps say,
        `HOLD_MAX_PACE`). `spin` runs its housekeeping after that message rather than just
        before it."""
        ref, nav, nxt = self._hold_ref, self.navigator, self.schedule.next_tick_ns
        if (ref is None or nav is None or nxt is None or not self._ever_aligned
                or not nav.aligned or not self._hold_paced):
            return 0
        return ref[0] + (nxt - ref[1])

    def _internal_error(self, exc) -> None:
        self.internal_errors += 1
        self.get_logger().error(
            f'internal error on an IMU message ({type(exc).__name__}: {exc}); sample '
            f'skipped, {self.internal_errors} so far', throttle_duration_sec=5.0)

    def _handle(self, msg, deferred=None, received_ns: int = 0) -> None:
        """One message: serialized CDR bytes (the subscription is raw) or an Imu object.
        With ``deferred`` (a list: `_process_batch`) the sample is queued in the navigator and
        what follows its navigation (time jump handling, `_accepted`) is appended there."""
        raw = isinstance(msg, (bytes, bytearray, memoryview))
        fields = decode_imu_cdr(msg) if raw else None
        if fields is None:
            if raw:  # not the plain little-endian layout: let rclpy decode it
                msg = deserialize_message(bytes(msg), Imu)
            stamp, w, a = msg.header.stamp, msg.angular_velocity, msg.linear_acceleration
            fields = (stamp.sec, stamp.nanosec, msg.header.frame_id, (w.x, w.y, w.z),
                      (a.x, a.y, a.z))
        sec, nanosec, frame_id, gyro, accel = fields
        gate = self.gate
        reason = gate.check_header(sec, nanosec, frame_id)
        if reason is not None:
            if reason == 'invalid_stamp':
                detail = (f'header stamp {sec}.{nanosec:09d} (zero, negative or nanosec >= '
                          '1e9; does the driver stamp?)')
            else:
                detail = (f'frame_id {frame_id!r} differs from the stream\'s '
                          f'{gate.frame_id!r} (call ~/reset to switch sensors)')
            self._warn_rejected(reason, None, detail)
            return
        ns = sec * _NS_PER_S + nanosec
        t = gate.time_s(ns)
        nav = self.navigator
        if nav is None:
            self._hold(t, ns, gyro, accel)
            return
        rejection = nav.feed(t, gyro, accel) if deferred is None else nav.queue(t, gyro, accel)
        if rejection is not None:
            self._warn_rejected(rejection, t)
            return
        if gate.jump is not None:
            t = gate.t_last_s  # 0 when the epoch moved to this sample
            if deferred is None:
                self._time_jumped(gate.jump, t, gate.rebased)
            else:
                deferred.append(('jump', gate.jump, t, gate.rebased))
        # the samples a forward jump held, navigated before this one (`InputGate.replayed`)
        if deferred is None:
            self.samples_accepted += len(gate.replayed)
            self._accepted(t, ns, gyro)
        else:
            deferred.extend(('held',) for _ in gate.replayed)
            deferred.append(('row', t, ns, gyro, received_ns))

    def _time_jumped(self, direction: str, t, rebased: bool = False) -> None:
        """The sample at ``t`` confirmed a time jump (`InputGate`): backward, or when the epoch
        moved to it (``rebased``), the navigator has re-initialised; the outputs restart too
        (as at ~/reset)."""
        if rebased:
            self._reset_navigation_outputs()
            self._gaps_seen = self.navigator.gaps if self.navigator is not None else 0
            self.last_state = None
            self.get_logger().warn(
                f'the first IMU stamps were off the time line (a bogus first stamp?): the time '
                f'base now starts at the stamp {self.gate.epoch_ns} ns, navigation restarted; '
                f'{self.gate.time_jumps} time jump(s) so far')
        elif direction == 'back':
            self._reset_navigation_outputs()
            self._gaps_seen = self.navigator.gaps if self.navigator is not None else 0
            self.last_state = None
            self.get_logger().warn(
                f'IMU stamps jumped back (to t = {t:.3f} s) and stayed back: navigation '
                're-initialised (input.reset_on_time_jump); restarts from the origin at the '
                f'next rest; {self.gate.time_jumps} time jump(s) so far')
        else:
            self.get_logger().warn(
                f'IMU stamps jumped forward (to t = {t:.3f} s) and stayed there: handled as a '
                f'gap; {self.gate.time_jumps} time jump(s) so far')

    def _hold(self, t, ns, gyro, accel) -> None:
        """Before the rate is known: the gate's sample rules, then hold the sample; once
        enough are held, build the navigator and navigate them in order."""
        gate = self.gate
        reason = gate.check(t, gyro, accel)
        if reason is not None:
            self._warn_rejected(reason, t)
            return
        if gate.rebased:
            t = gate.t_last_s  # 0: the epoch moved to this sample
        if (gate.jump == 'back' or gate.rebased) and self._pending:
            # The held samples belong to the time line left behind: dropped, counted.
            gate.discard_accepted('rate_unknown', len(self._pending), keep_clock=True)
            self._pending = []
            self._time_jumped(gate.jump, t, gate.rebased)
        elif gate.jump is not None:
            self._time_jumped(gate.jump, t, gate.rebased)
        self._pending.extend((t_k, ns if ns_k is None else ns_k, g_k, a_k, c_k)
                             for t_k, ns_k, g_k, a_k, c_k in gate.replayed)  # held by a jump
        self._pending.append((t, ns, gyro, accel, gate.last_clip_gyro))
        nominal = self.cfg.input.nominal_rate_hz
        if nominal > 0:
            self.rate_hz = nominal
        elif len(self._pending) >= RATE_ESTIMATE_SAMPLES:
            rate = estimate_rate_hz([p[0] for p in self._pending])
            if not plausible_rate_hz(rate):
                n = len(self._pending)
                self._pending = []
                gate.discard_accepted('rate_unknown', n)
                lo, hi = RATE_LIMITS_HZ
                self._warn_rejected('rate_unknown', None, f'{n} samples dropped: their stamps '
                                    f'give {rate:.3g} Hz, outside [{lo:g}, {hi:g}] Hz')
                return
            self.rate_hz = rate
            self.get_logger().info(f'sample rate {self.rate_hz:.6g} Hz (estimated from the '
                                   f'first {len(self._pending)} stamps)')
        else:
            return
        self.navigator = nav = Navigator(self.cfg, rate_hz=self.rate_hz, gate=gate)
        pending, self._pending = self._pending, []
        for t_k, ns_k, gyro_k, accel_k, clip_k in pending:
            nav.feed_admitted(t_k, gyro_k, accel_k, clipped_gyro_axes=clip_k)
            self._accepted(t_k, ns_k, gyro_k)

    def _accepted(self, t, ns, gyro, row=None) -> None:
        """After the navigator took a sample: count it, then publish what the output policy
        says (`PublicationSchedule`). ``row``: (`NavResult`, row, gap check here) of a batch
        (`_process_batch`), whose row is the sample's state; else the navigator's state."""
        nav = self.navigator
        self.samples_accepted += 1
        self._state_source = nav  # `last_state` is built from it when read
        self.last_stamp_ns = ns
        if nav.gaps != self._gaps_seen and (row is None or row[2]):
            self._gaps_seen = nav.gaps
            self.get_logger().warn(
                f'gap in IMU stamps before t = {t:.3f} s (longer than input.max_gap_s = '
                f'{nav.cfg.input.max_gap_s:g} s): navigation paused until the next rest; '
                f'{self.gaps} gap(s) so far', throttle_duration_sec=5.0)
        if row is None:
            stance, aligned = nav.stance, nav.aligned
        else:
            stance, aligned = bool(row[0].stance[row[1]]), bool(row[0].aligned[row[1]])
        if stance:
            self._last_stance_t = t
        flags = self.schedule.step(ns, stance, aligned)
        if flags & STANCE:
            self._stance_pub.publish(_STANCE_CDR[stance])
        if not aligned:
            return
        if not self._ever_aligned:
            self._ever_aligned = True
            self._last_stance_t = t
            self.get_logger().info(f'aligned at t = {t:.3f} s; publishing')
        if flags & (NAVIGATION | PATH):
            gyro_var = self.navigator.cfg.imu.arw_rad_per_sqrt_s**2 * self.rate_hz
            state = self.last_state if row is None else row[0].row_state(row[1])
            rec = state_records(state, ns, gyro, gyro_var)
            if flags & NAVIGATION:
                self._publish_navigation(rec)
            if flags & PATH:
                self._append_path(rec)

    def _warn_rejected(self, reason: str, t, detail: str | None = None) -> None:
        """Log a rejection at most once per `REJECTION_LOG_PERIOD_S` (the gate counts every
        one); nothing is formatted for the messages that are not logged."""
        now = time.monotonic()
        if now - self._reject_logged_s < REJECTION_LOG_PERIOD_S:
            return
        self._reject_logged_s = now
        if detail is None:
            detail = _REJECTION_DETAIL.get(reason, reason)
            if t is not None:
                detail += f' (t = {t:.6f} s)'
        totals = ', '.join(f'{k} {v}' for k, v in self.rejection_counts().items() if v)
        self.get_logger().warn(f'rejected IMU message: {reason}: {detail}; totals: {totals} '
                               f'(logged at most every {REJECTION_LOG_PERIOD_S:g} s)')

    # -- output -------------------------------------------------------------------------------
    def _encoder(self, strings, n_doubles) -> RowEncoder:
        """The cached one-row CDR encoder of a layout (`RowEncoder`; frames change rarely)."""
        key = (tuple(strings), n_doubles)
        enc = self._encoders.get(key)
        if enc is None:
            if len(self._encoders) > 16:
                self._encoders.clear()
            enc = self._encoders[key] = RowEncoder(strings, n_doubles)
        return enc

    def _publish_navigation(self, rec) -> None:
        """The outputs of one record row in `output_policy.NAVIGATION_ORDER`:
        ~/walking_direction, ~/analytic_pose (once the gait is known), ~/odom, ~/pose last.
        Each goes out pre-serialized (`RowEncoder`: the bytes rclpy would make of the message,
        in microseconds instead of a Python message built and converted)."""
        ns = int(rec.stamp_ns[0])
        world = self.cfg.node.world_frame
        pose_doubles = np.concatenate((rec.position_m[0], rec.orientation_xyzw[0],
                                       rec.pose_covariance[0].ravel()))
        self._publish_direction_and_bound(rec, ns, world, pose_doubles)
        child = child_frame_id(self.cfg.frames.body, self.gate.frame_id)
        self._odom_pub.publish(self._encoder((world, child), 85).encode(ns, np.concatenate((
            pose_doubles, rec.linear_velocity_m_s[0], rec.angular_velocity_rad_s[0],
            rec.twist_covariance[0].ravel()))))
        self._pose_pub.publish(self._encoder((world,), 43).encode(ns, pose_doubles))
        self.poses_published += 1

        if self._tf_pub is not None and self.cfg.node.publish_tf:
            tf = transform_record(rec, 0, world, child)
            if tf is not None:
                t = TransformStamped()
                t.header.stamp = ns_to_stamp(ns)
                t.header.frame_id = world
                t.child_frame_id = tf.child_frame
                tr, r = t.transform.translation, t.transform.rotation
                tr.x, tr.y, tr.z = tf.translation_m
                r.x, r.y, r.z, r.w = tf.rotation_xyzw
                self._tf_pub.publish(TFMessage(transforms=[t]))

    def _publish_direction_and_bound(self, rec, ns, world, pose_doubles) -> None:
        """~/walking_direction (unit, world frame ENU) and, once the gait is known,
        ~/analytic_pose (the path-aware bound: the pose with its horizontal covariance
        replaced) of one record row, stamp ``ns``; pre-serialized."""
        self._direction_pub.publish(self._encoder((world,), 3).encode(
            ns, rec.walking_direction[0]))
        if rec.has_analytic[0]:
            nav = self.navigator
            if nav is not None and nav.gait.version != self._validity_gait_version:
                # a new gait estimate: ~/analytic_validity (if changed) before the bound
                self._validity_gait_version = nav.gait.version
                self._publish_validity(nav.analytic_validity())
            self._analytic_pub.publish(self._encoder((world,), 43).encode(ns, np.concatenate(
                (pose_doubles[:7], rec.analytic_covariance[0].ravel()))))

    def _append_path(self, rec) -> None:
        """Add a footfall to ~/path and publish it. The path goes out pre-serialized
        (`path_cdr`): each pose is encoded once, when added, so publishing costs a join rather
        than rclpy's conversion of up to ``node.path_length`` Python messages (milliseconds)."""
        ns = int(rec.stamp_ns[0])
        frame = self.cfg.node.world_frame
        pose = (ns, frame, tuple(float(c) for c in rec.position_m[0]),
                tuple(float(c) for c in rec.orientation_xyzw[0]))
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
        """Rejected messages per reason since start (across resets): the gate's counters."""
        return dict(self.gate.rejections)

    @property
    def gaps(self) -> int:
        return self._retired['gaps'] + (self.navigator.gaps if self.navigator else 0)

    @property
    def time_jump_resets(self) -> int:
        """Re-initialisations at backward time jumps (every navigator's since start)."""
        return self._retired['time_jump_resets'] + (
            self.navigator.jump_resets if self.navigator else 0)

    @property
    def realignments(self) -> int:
        return self._retired['realignments'] + (
            self.navigator.realignments if self.navigator else 0)

    # -- reset --------------------------------------------------------------------------------
    def _reset_navigation_outputs(self) -> None:
        self.schedule.reset()
        self._ever_aligned = False
        self._last_stance_t = None
        self._gaps_seen = 0
        self._path.clear()
        self._validity_gait_version = None  # gait estimate ~/analytic_validity was checked for

    def _replace_navigator(self) -> None:
        nav = self.navigator
        self.gate.configure(self.cfg.imu)
        self.gate.reset_on_time_jump = self.cfg.input.reset_on_time_jump
        if nav is not None:
            self._retired['gaps'] += nav.gaps
            self._retired['realignments'] += nav.realignments
            self._retired['time_jump_resets'] += nav.jump_resets
            self.navigator = Navigator(self.cfg, rate_hz=self.rate_hz, gate=self.gate)
        self._reset_navigation_outputs()

    def reset(self) -> None:
        """Re-initialise: restart from the origin at the next rest with the current parameters
        (the stream's time order and frame_id are learnt again; counters keep counting)."""
        self.gate.restart()
        self._replace_navigator()
        self.last_state = None

    def _on_reset(self, request, response):
        self.reset()
        response.success = True
        response.message = (f'navigation restarts from the origin at the next rest, heading '
                            f'{self.cfg.alignment.initial_yaw_deg:g} deg')
        self.get_logger().info(f'reset: {response.message}')
        return response

    # -- diagnostics --------------------------------------------------------------------------
    def _health_period_s(self) -> float:
        """The stale check runs 4 times per ``node.stale_timeout_s``."""
        return max(0.01, self.cfg.node.stale_timeout_s / 4.0)

    def _check_health(self) -> None:
        """Steady-clock timer: publish the diagnostics at once when the input goes stale (no
        message for ``node.stale_timeout_s``), not at the next period."""
        last = self._last_arrival
        stale = last is not None and time.monotonic() - last > self.cfg.node.stale_timeout_s
        if stale and not self._stale_flagged:
            self.publish_diagnostics()
        self._stale_flagged = stale

    def diagnostic_snapshot(self) -> diagnostics.DiagnosticSnapshot:
        """What the diagnostics are computed from, read now (no state changes)."""
        nav = self.navigator
        g = nav.gait if nav is not None else None
        nan = math.nan
        gait = {'stride_period_s': g.stride_period_s if g else nan,
                'stance_s': g.stance_s if g else nan,
                'stance_fraction': g.stance_fraction if g else nan,
                'stride_length_m': g.stride_length_m if g else nan,
                'mean_speed_mps': g.mean_speed_mps if g else nan,
                'strides': g.strides if g else 0}
        return diagnostics.DiagnosticSnapshot(
            state=self.last_state, gait=gait, input_rate_hz=self.gate.rate_hz,
            nominal_rate_hz=self.cfg.input.nominal_rate_hz,
            navigator_rate_hz=self.rate_hz if self.rate_hz else nan,
            imu_publishers=self.count_publishers(self._imu_sub.topic_name),
            messages_received=self.messages_received, samples_accepted=self.samples_accepted,
            poses_published=self.poses_published, rejections=self.rejection_counts(),
            clipped=dict(self.gate.clipped), gaps=self.gaps, realignments=self.realignments,
            internal_errors=self.internal_errors, latency=self.latency.snapshot(),
            wall_s=time.monotonic(), last_arrival_s=self._last_arrival,
            rate_known=bool(self.rate_hz), last_stance_t_s=self._last_stance_t,
            imu_topic=self._imu_sub.topic_name, time_jumps=self.gate.time_jumps,
            time_jump_resets=self.time_jump_resets, interleaving=self.gate.interleaving or '',
            interleaving_detections=self.gate.interleaving_detections,
            analytic_validity=nav.analytic_validity() if nav is not None else None,
            stale_timeout_s=self.cfg.node.stale_timeout_s,
            last_stamp_ns=self.last_stamp_ns,
            degraded=bool(nav is not None and nav.degraded),
            short_step_fraction=self.gate.short_step_fraction)

    def diagnostic_values(self) -> dict:
        """The numeric diagnostics (NaN where unknown); reading them changes nothing."""
        return diagnostics.diagnostic_values(self.diagnostic_snapshot())

    def diagnostic_status(self, snapshot=None) -> DiagnosticStatus:
        """Level, reasons and values, relative to the last publication; changes nothing."""
        snap = snapshot or self.diagnostic_snapshot()
        v = diagnostics.diagnostic_values(snap)
        verdict = diagnostics.assess(snap, v, self._diag_mark)
        v['receive_rate_hz'] = verdict.receive_rate_hz
        v['stamp_rate_hz'] = verdict.stamp_rate_hz
        v['expected_rate_hz'] = verdict.expected_rate_hz
        status = DiagnosticStatus()
        status.level = bytes([verdict.level])
        status.name = f'{self.get_name()}: navigation'
        status.hardware_id = self.gate.frame_id or ''
        status.message = verdict.message
        status.values = [KeyValue(key=k, value=diagnostics.format_value(x))
                         for k, x in v.items()]
        return status

    def publish_diagnostics(self) -> None:
        """Publish the status, then start the next window: the changes are counted from here
        and the latency statistics restart."""
        snap = self.diagnostic_snapshot()
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [self.diagnostic_status(snap)]
        self._diag_pub.publish(arr)
        self._diag_mark = diagnostics.mark_of(snap, diagnostics.diagnostic_values(snap))
        self.latency.reset_window()
        self._publish_validity(snap.analytic_validity)

    def _publish_validity(self, validity) -> None:
        """``~/analytic_validity`` when the bound's model starts or stops applying (or the
        reasons change): DiagnosticStatus, level OK / WARN (`diagnostics.validity_report`)."""
        report = diagnostics.validity_report(validity)
        if report is None:
            return
        level, message, values = report
        flags = (level, bool(validity['vrw_flag']), bool(validity['high_arw_flag']))
        if flags == self._validity_sent:
            return
        self._validity_sent = flags
        status = DiagnosticStatus()
        status.level = bytes([level])
        status.name = f'{self.get_name()}: analytic bound'
        status.hardware_id = self.gate.frame_id or ''
        status.message = message
        status.values = [KeyValue(key=k, value=diagnostics.format_value(x))
                         for k, x in values.items()]
        self._validity_pub.publish(status)


# -- spinning ---------------------------------------------------------------------------------
def spin(node: ZuptNode) -> None:
    """Spin the node until shutdown with the cheap IMU path of `fast_spin.spin` (the queued IMU
    messages are taken when the subscription fires, after the hold of `imu_hold_until_ns`;
    timers every `fast_spin.HOUSEKEEPING_PERIOD_S`, services and parameters every
    `fast_spin.SERVICE_POLL_PERIOD_S`), falling back to the executor."""
    fast_spin.spin(node, node._imu_sub, node.take_queued_imu, node.imu_taker,
                   hold=node.imu_hold_until_ns, tick_due=node.imu_tick_due_ns)


# -- command line -----------------------------------------------------------------------------
USAGE = """usage: zupt_node [--ros-args --params-file config/zupt.yaml [-p key:=value ...]
                  [-r imu:=imu/data_raw]]

Foot-mounted ZUPT navigation node: subscribes imu (sensor_msgs/Imu), publishes ~/pose, ~/odom,
~/analytic_pose, ~/walking_direction, ~/stance, ~/path and /diagnostics; services ~/reset.
Exit code 2 on a bad parameter."""


def _params_files(args) -> list:
    out = []
    for i, a in enumerate(args):
        if a == '--params-file' and i + 1 < len(args):
            out.append(args[i + 1])
    return out


def _node_identity(args) -> tuple[str, str]:
    """(node name, namespace) after ``-r __node:=`` / ``-r __ns:=`` remaps in ``args``."""
    name, namespace = NODE_NAME, '/'
    for i, a in enumerate(args[:-1]):
        if a in ('-r', '--remap'):
            target, _, value = args[i + 1].partition(':=')
            if target in ('__node', '__name') and value:
                name = value
            elif target == '__ns' and value:
                namespace = value if value.startswith('/') else '/' + value
    return name, namespace


def _check_params_files(args) -> str | None:
    """The ``--params-file`` arguments: each exists and passes the core's file rules
    (NavConfig.from_yaml's) before rcl reads it; None, or the refusal."""
    name, namespace = _node_identity(args)
    for path in _params_files(args):
        if not os.path.isfile(path):
            return f'parameters file {path!r} not found'
        try:
            load_parameter_file(path, name, namespace)
        except ConfigError as exc:
            return str(exc)
    return None


def main(argv=None) -> int:
    """Console script ``zupt_node`` (``python -m zupt_ros.ros.node``); returns the exit code
    (the rules of `console.run`)."""
    return console.run('zupt_node', USAGE, argv, ZuptNode, spin, errors=(ConfigError,),
                       check=_check_params_files)


if __name__ == '__main__':
    sys.exit(main())
