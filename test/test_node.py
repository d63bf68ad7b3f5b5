"""Specification of zupt_ros.ros.node.ZuptNode, in-process, over real rclpy + DDS.

A feeder node publishes sensor_msgs/Imu on ``imu``; one SingleThreadedExecutor spins it and the
ZuptNode. Messages go out in bursts and the executor is spun until the node has received every
one of them (a test fails, with the counts, if DDS lost any), so each test is deterministic.
The reference is `Navigator.run` on the same samples and the same stamps: the node drives the
same pipeline, so its published ENU outputs equal the reference to rounding.
"""

import math
import time

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseWithCovarianceStamped, Vector3Stamped
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from nav_msgs.msg import Odometry, Path
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from zupt_ros.core.config import ConfigError, NavConfig, parameter_schema
from zupt_ros.core.input_gate import JUMP_CONFIRM_SAMPLES, relative_time_s
from zupt_ros.core.pipeline import Navigator
from zupt_ros.core.sim import simulate_walk
from zupt_ros.core.so3 import quaternion_to_dcm
from zupt_ros.ros import frames
from zupt_ros.ros.node import ZuptNode, ns_to_stamp, stamp_to_ns

BASE_NS = 1_700_000_000 * 10**9  # an epoch-like first stamp
RATE_HZ = 100.0
STEP_NS = 10_000_000
TIMEOUT_S = 20.0
OUTPUT_TOPICS = {
    'pose': ('/zupt_node/pose', PoseWithCovarianceStamped),
    'analytic': ('/zupt_node/analytic_pose', PoseWithCovarianceStamped),
    'direction': ('/zupt_node/walking_direction', Vector3Stamped),
    'odom': ('/zupt_node/odom', Odometry),
    'stance': ('/zupt_node/stance', Bool),
    'path': ('/zupt_node/path', Path),
    'diag': ('/diagnostics', DiagnosticArray),
}



def imu_msg(stamp_ns, gyro, accel, frame_id='imu_link', sec=None, nanosec=None):
    m = Imu()
    if sec is None:
        m.header.stamp = ns_to_stamp(stamp_ns)
    else:
        m.header.stamp.sec, m.header.stamp.nanosec = sec, nanosec
    m.header.frame_id = frame_id
    m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = (float(c) for c in gyro)
    a = m.linear_acceleration
    a.x, a.y, a.z = (float(c) for c in accel)
    return m


class Harness:
    """ZuptNode + feeder node + output subscriptions on one executor."""

    def __init__(self, context, **overrides):
        # The tests publish in bursts, not as a live stream: no stale verdict between bursts.
        overrides.setdefault('node.stale_timeout_s', 30.0)
        params = [Parameter(k, value=v) for k, v in overrides.items()]
        self.node = ZuptNode(context=context, parameter_overrides=params)
        self.feeder = rclpy.create_node('zupt_test_feeder', context=context)
        self.pub = self.feeder.create_publisher(Imu, 'imu', 10)
        self.out = {name: [] for name in OUTPUT_TOPICS}
        for name, (topic, kind) in OUTPUT_TOPICS.items():
            self.feeder.create_subscription(kind, topic, self.out[name].append, 100000)
        self.reset_client = self.feeder.create_client(Trigger, '/zupt_node/reset')
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.feeder)
        self.sent = 0
        self.spin_until(lambda: self.pub.get_subscription_count() >= 1
                        and self.node._pose_pub.get_subscription_count() >= 1
                        and self.node._diag_pub.get_subscription_count() >= 1,
                        'discovery of the feeder and output subscriptions')

    def spin_until(self, predicate, what, timeout_s=TIMEOUT_S):
        end = time.monotonic() + timeout_s
        while not predicate():
            if time.monotonic() > end:
                pytest.fail(f'timed out waiting for {what}', pytrace=False)
            self.executor.spin_once(timeout_sec=0.02)

    def drain(self, quiet_spins=10):
        """Spin until the node's outputs stop arriving (no new pose, odometry, stance or path
        message over ``quiet_spins`` consecutive spins): the node handles a burst of IMU
        messages in one callback, so its outputs queue up behind it."""
        def sizes():
            return [len(v) for k, v in self.out.items() if k != 'diag']
        quiet, last = 0, sizes()
        end = time.monotonic() + TIMEOUT_S
        while quiet < quiet_spins and time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)
            now = sizes()
            quiet = quiet + 1 if now == last else 0
            last = now

    def publish(self, msgs, burst=50):
        """Publish in bursts; after each, spin until the node has received all so far."""
        msgs = list(msgs)
        for k in range(0, len(msgs), burst):
            for m in msgs[k:k + burst]:
                self.pub.publish(m)
                self.sent += 1
            self.spin_until(lambda: self.node.messages_received >= self.sent,
                            f'the node to receive {self.sent} messages (it has '
                            f'{self.node.messages_received}: DDS dropped some?)')
        self.drain()

    def latest_diagnostics(self, predicate=lambda s: True, what='diagnostics'):
        """Spin until a /diagnostics status satisfying ``predicate`` arrives; return it with
        its values as floats."""
        found = []

        def check():
            for arr in self.out['diag'][len(found):]:
                found.append(arr)
            for arr in reversed(found):
                st_ = arr.status[0]
                if predicate(_values(st_)):
                    self._diag = st_
                    return True
            return False
        self.out['diag'].clear()
        self.spin_until(check, what)
        return self._diag, _values(self._diag)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.feeder.destroy_node()


def _values(status: DiagnosticStatus) -> dict:
    return {kv.key: float(kv.value) if kv.value not in ('true', 'false') else kv.value == 'true'
            for kv in status.values}


@pytest.fixture
def harness(context):
    h = Harness(context, **{'node.diagnostics_period_s': 0.05})
    yield h
    h.close()


def walk_messages(walk, first_ns=BASE_NS, frame_id='imu_link'):
    stamps = [first_ns + int(round(t * 1e9)) for t in walk.t_s]
    msgs = [imu_msg(s, g, a, frame_id) for s, g, a in
            zip(stamps, walk.gyro_rad_s, walk.accel_m_s2, strict=True)]
    return stamps, msgs


def reference(node, stamps, gyro, accel):
    """Navigator.run on the same samples, with the node's time base and rate."""
    t = np.array([relative_time_s(s, node.epoch_ns) for s in stamps])
    nav = Navigator(node.cfg, rate_hz=node.rate_hz)
    return nav.run(t, np.asarray(gyro), np.asarray(accel), keep_full_covariance=True), nav


def enu(p_ned):
    """Independent NED -> ENU for the assertions."""
    return np.array([p_ned[1], p_ned[0], -p_ned[2]])


def xyz(point):
    return np.array([point.x, point.y, point.z])


# ---------------------------------------------------------------------------------------------
# A clean walk


@pytest.fixture(scope='module')
def walk_north():
    return simulate_walk(20.0, rate_hz=RATE_HZ, heading_rad=0.0, seed=1)


def test_walk_north_outputs_equal_the_pipeline_in_enu(harness, walk_north):
    """20 s walk north at 100 Hz: every ~/pose equals Navigator.run at the sample with the same
    stamp (ENU: walking north is +y) to 1e-9 m, with the 6x6 covariance of the same state; the
    publication grid is 50 Hz of IMU-stamp time; the walk ends ~25 m north."""
    stamps, msgs = walk_messages(walk_north)
    harness.publish(msgs)
    node = harness.node
    assert node.messages_received == len(msgs) == node.samples_accepted
    assert node.rate_hz == pytest.approx(RATE_HZ, rel=1e-12)
    ref, _ = reference(node, stamps, walk_north.gyro_rad_s, walk_north.accel_m_s2)
    index = {s: k for k, s in enumerate(stamps)}
    poses = harness.out['pose']
    assert len(poses) == node.poses_published > 500
    first_aligned = int(np.argmax(ref.aligned))
    pose_idx = [index[stamp_to_ns(p.header.stamp)] for p in poses]
    assert pose_idx[0] == first_aligned
    assert np.all(np.diff([stamps[k] for k in pose_idx]) == 20_000_000)
    for p, k in zip(poses, pose_idx, strict=True):
        assert p.header.frame_id == 'odom'
        np.testing.assert_allclose(xyz(p.pose.pose.position), enu(ref.position[k]),
                                   rtol=0, atol=1e-9)
    last, k = poses[-1], pose_idx[-1]
    o = last.pose.pose.orientation
    q_ref = frames.c_bn_to_enu_quaternion_xyzw(quaternion_to_dcm(ref.attitude[k]))
    assert abs(np.dot([o.x, o.y, o.z, o.w], q_ref)) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(np.array(last.pose.covariance).reshape(6, 6),
                               frames.pose_covariance_enu(ref.covariance[k]),
                               rtol=1e-9, atol=1e-15)
    end = xyz(last.pose.pose.position)
    assert end[1] == pytest.approx(walk_north.position_m[-1, 0], abs=0.1)
    assert abs(end[0]) < 0.05


def test_walk_north_odometry_analytic_pose_stance_and_path(harness, walk_north):
    """~/odom repeats the pose and gives the body-frame velocity C^T v (child frame imu_link);
    ~/analytic_pose has eqs. (11)/(12) sigmas as its horizontal principal axes, the larger one
    along north; ~/stance reports every stance change; ~/path holds one pose per footfall."""
    stamps, msgs = walk_messages(walk_north)
    harness.publish(msgs)
    ref, _ = reference(harness.node, stamps, walk_north.gyro_rad_s, walk_north.accel_m_s2)
    index = {s: k for k, s in enumerate(stamps)}

    odoms = harness.out['odom']
    assert len(odoms) == len(harness.out['pose'])
    for od in odoms[::50] + odoms[-1:]:
        k = index[stamp_to_ns(od.header.stamp)]
        assert (od.header.frame_id, od.child_frame_id) == ('odom', 'imu_link')
        np.testing.assert_allclose(xyz(od.pose.pose.position), enu(ref.position[k]), atol=1e-9)
        c_bn = quaternion_to_dcm(ref.attitude[k])
        np.testing.assert_allclose(xyz(od.twist.twist.linear), c_bn.T @ ref.velocity[k],
                                   atol=1e-9)
        tcov = np.array(od.twist.covariance).reshape(6, 6)
        assert np.all(np.linalg.eigvalsh(tcov) > 0)

    analytic = harness.out['analytic']
    assert 0 < len(analytic) < len(harness.out['pose'])  # only once the gait is estimated
    a = analytic[-1]
    k = index[stamp_to_ns(a.header.stamp)]
    cov = np.array(a.pose.covariance).reshape(6, 6)
    w, vec = np.linalg.eigh(cov[0:2, 0:2])
    np.testing.assert_allclose(sorted([ref.sigma_par_analytic[k] ** 2,
                                       ref.sigma_perp_analytic[k] ** 2]), w, rtol=1e-6)
    major = vec[:, np.argmax(w)] if ref.sigma_par_analytic[k] > ref.sigma_perp_analytic[k] \
        else vec[:, np.argmin(w)]
    assert abs(major[1]) == pytest.approx(1.0, abs=1e-3)  # along-track = ENU y = north
    np.testing.assert_allclose(cov[2:6, 2:6], frames.pose_covariance_enu(
        ref.covariance[k])[2:6, 2:6], rtol=1e-9, atol=1e-15)

    received = [m.data for m in harness.out['stance']]
    dedup = [v for i, v in enumerate(received) if i == 0 or v != received[i - 1]]
    ref_st = ref.stance.tolist()
    ref_dedup = [v for i, v in enumerate(ref_st) if i == 0 or v != ref_st[i - 1]]
    assert dedup == ref_dedup
    assert dedup.count(True) > 15

    path = harness.out['path'][-1]
    a0 = int(np.argmax(ref.aligned))
    onsets = [k for k in range(a0 + 1, len(ref_st)) if ref_st[k] and not ref_st[k - 1]]
    assert len(path.poses) == 1 + len(onsets)
    assert path.header.frame_id == 'odom'
    for ps, k in zip(path.poses, [a0] + onsets, strict=True):
        assert stamp_to_ns(ps.header.stamp) == stamps[k]
        np.testing.assert_allclose(xyz(ps.pose.position), enu(ref.position[k]), atol=1e-9)


def test_walking_direction_goes_with_every_pose(harness, walk_north):
    """~/walking_direction: one Vector3Stamped per ~/pose with the same stamp, frame odom, a
    unit ENU vector: north (+y) on a walk north once the first stride is known; the analytic
    pose's along-track axis lies along it."""
    stamps, msgs = walk_messages(walk_north)
    harness.publish(msgs)
    ref, _ = reference(harness.node, stamps, walk_north.gyro_rad_s, walk_north.accel_m_s2)
    poses, dirs = harness.out['pose'], harness.out['direction']
    assert len(dirs) == len(poses) > 100
    assert [stamp_to_ns(d.header.stamp) for d in dirs] == [stamp_to_ns(p.header.stamp)
                                                            for p in poses]
    index = {s: k for k, s in enumerate(stamps)}
    for d in dirs:
        v = np.array([d.vector.x, d.vector.y, d.vector.z])
        assert d.header.frame_id == 'odom'
        assert np.linalg.norm(v) == pytest.approx(1.0, abs=1e-12) and v[2] == 0.0
        k = index[stamp_to_ns(d.header.stamp)]
        dn, de = ref.walking_direction_ne[k]
        np.testing.assert_allclose(v[:2], [de, dn], atol=1e-12)
    assert dirs[-1].vector.y == pytest.approx(1.0, abs=0.01)
    a = harness.out['analytic'][-1]
    d = next(x for x in dirs if x.header.stamp == a.header.stamp)
    u = np.array([d.vector.x, d.vector.y])
    c = np.array(a.pose.covariance).reshape(6, 6)[:2, :2]
    k = index[stamp_to_ns(a.header.stamp)]
    assert u @ c @ u == pytest.approx(ref.sigma_par_analytic[k] ** 2, rel=1e-9)


def test_ratio_check_is_suppressed_while_the_model_does_not_apply(context, walk_north):
    """With a VRW-dominated IMU (20 mg/sqrt(Hz) configured) the bound's VRW flag is raised: the
    status says the ratio check is suppressed and why, without a WARN. With the default IMU
    (1 mg/sqrt(Hz)) the model applies and the check runs."""
    _, msgs = walk_messages(walk_north)
    n = len(msgs)
    for vrw_mg, valid in ((20.0, False), (NavConfig().imu.accel_vrw_mg_rt_hz, True)):
        h = Harness(context, **{'node.diagnostics_period_s': 0.05,
                                'imu.accel_vrw_mg_rt_hz': vrw_mg})
        try:
            h.publish(msgs)
            status, v = h.latest_diagnostics(lambda v: v['messages_received'] == n)
        finally:
            h.close()
        assert v['analytic_valid'] is valid
        assert (v['analytic_vrw_ratio'] > 0.1) is not valid
        suppressed = ('ratio check suppressed: the analytic model does not apply (VRW not '
                      'negligible') in status.message
        assert suppressed is not valid
        if not valid:
            assert 'exceeds analytic bound' not in status.message


def test_walk_north_diagnostics(harness, walk_north):
    """/diagnostics reports OK with the numeric key-values: filter and analytic sigmas, CEP50,
    their ratio, gait, input rate, counts (all zero rejections) and processing latency."""
    _, msgs = walk_messages(walk_north)
    harness.publish(msgs)
    n = len(msgs)
    status, v = harness.latest_diagnostics(lambda v: v['messages_received'] == n)
    assert status.level == DiagnosticStatus.OK, status.message
    assert status.name == 'zupt_node: navigation'
    assert status.hardware_id == 'imu_link'
    for key in ('sigma_parallel_m', 'sigma_perpendicular_m', 'sigma_parallel_analytic_m',
                'sigma_perpendicular_analytic_m', 'cep50_m', 'filter_to_analytic_ratio'):
        assert math.isfinite(v[key]) and v[key] > 0, key
    assert v['stride_period_s'] == pytest.approx(walk_north.gait.stride_period_s, abs=0.02)
    assert 0.3 < v['stance_fraction'] < 0.7
    assert v['input_rate_hz'] == pytest.approx(RATE_HZ, rel=1e-9)
    assert v['samples_accepted'] == n
    assert v['rejected_total'] == 0 and v['gaps'] == 0 and v['internal_errors'] == 0
    assert v['aligned'] is True and v['short_step_fraction'] == 0.0
    # CEP50 lies between the smaller and larger principal sigma times 1.1774.
    small, large = sorted([v['sigma_parallel_m'], v['sigma_perpendicular_m']])
    assert 0.67 * large <= v['cep50_m'] <= 1.1775 * large
    assert v['position_north_m'] == pytest.approx(walk_north.position_m[-1, 0], abs=0.1)


def test_no_pose_before_alignment_and_diagnostics_say_waiting_for_rest(harness, walk_north):
    """Half a second of rest is not enough to align (alignment.rest_s = 1 s, rest continues):
    nothing is published on ~/pose, and diagnostics warn 'not aligned: waiting for rest'."""
    _, msgs = walk_messages(walk_north)
    harness.publish(msgs[:50])
    status, v = harness.latest_diagnostics(lambda v: v['messages_received'] == 50)
    assert harness.out['pose'] == [] and harness.out['odom'] == []
    assert status.level == DiagnosticStatus.WARN
    assert 'not aligned: waiting for rest' in status.message
    assert v['aligned'] is False
    assert math.isnan(v['sigma_parallel_m'])
    assert harness.out['stance'] and harness.out['stance'][-1].data is True


def test_stamps_taken_on_delivery_in_packets_put_the_diagnostics_at_warn(harness, walk_north):
    """The walk delivered in packets of 4 (40 ms) and stamped on arrival (the packet's last
    sample time, + 1 us per message): 3/4 of the steps are below half a period
    (``short_step_fraction``, `InputGate.short_step_fraction`) and the diagnostics WARN; the
    walk's own stamps read 0 (test_walk_north_... publishes those)."""
    stamps, _ = walk_messages(walk_north)
    n = len(stamps)
    last = np.minimum(np.arange(n) // 4 * 4 + 3, n - 1)
    late = [stamps[j] + 1000 * (k % 4) for k, j in enumerate(last)]
    harness.publish([imu_msg(s, g, a) for s, g, a in
                     zip(late, walk_north.gyro_rad_s, walk_north.accel_m_s2, strict=True)])
    node = harness.node
    v = node.diagnostic_values()
    assert v['rejected_total'] == 0 and node.samples_accepted == n
    assert v['short_step_fraction'] == pytest.approx(0.75, abs=0.01)
    status = node.diagnostic_status()
    assert status.level == DiagnosticStatus.WARN and 'IMU stamps bunched' in status.message


def test_reading_diagnostics_changes_nothing_publishing_starts_a_new_window(context,
                                                                             walk_north):
    """diagnostic_values() and diagnostic_status() are pure reads (the latency window and the
    'since last time' counts stay); publish_diagnostics() then starts a new window."""
    h = Harness(context, **{'node.diagnostics_period_s': 60.0})
    try:
        _, msgs = walk_messages(walk_north)
        h.publish(msgs[:300])
        node = h.node
        node.publish_diagnostics()
        h.publish([imu_msg(BASE_NS + 320 * STEP_NS, (0, 0, 0), (0, 0, -9.8))] * 2)
        first, second = node.diagnostic_values(), node.diagnostic_values()
        assert first['processing_latency_p50_ms'] == second['processing_latency_p50_ms'] > 0
        assert node.diagnostic_status().message == node.diagnostic_status().message
        assert '1 IMU message(s) rejected' in node.diagnostic_status().message
        node.publish_diagnostics()
        after = node.diagnostic_values()
        assert math.isnan(after['processing_latency_p50_ms'])  # a new, empty window
        assert 'rejected' not in node.diagnostic_status().message
        assert after['rejected_total'] == first['rejected_total'] == 1  # counts are kept
    finally:
        h.close()


# ---------------------------------------------------------------------------------------------
# Bad input


def test_bad_input_is_rejected_counted_and_leaves_the_filter_unchanged(harness, walk_north):
    """NaN and inf values, a backwards and a repeated stamp, an acceleration beyond the hard
    limit (100 g), a frame_id change and a zero stamp, injected during a stance: each is
    rejected and counted under its reason; the filter state is bit-identical afterwards and
    the rest of the walk gives the same track as the reference without the bad messages. A
    0.5 s gap mid-swing then pauses navigation until the next rest (gaps = 1) and the track
    still equals the reference."""
    node = harness.node
    stamps, msgs = walk_messages(walk_north)
    st_ = walk_north.stance
    k_bad = next(k for k in range(500, len(st_)) if st_[k] and st_[k - 1] and st_[k + 1])
    harness.publish(msgs[:k_bad + 1])
    ekf = node.navigator.ekf
    before = (list(ekf.pos), list(ekf.vel), ekf.q, ekf.cov.copy(), node.samples_accepted)
    g, a = walk_north.gyro_rad_s[k_bad], walk_north.accel_m_s2[k_bad]
    s = stamps[k_bad]
    bad = [
        imu_msg(s + 1_000_000, [math.nan, 0, 0], a),
        imu_msg(s + 2_000_000, g, [0, math.inf, 0]),
        imu_msg(s - 5_000_000, g, a),  # backwards
        imu_msg(s, g, a),  # repeated
        imu_msg(s + 3_000_000, g, [0.0, 0.0, -1000.0]),  # beyond 50 g
        imu_msg(s + 4_000_000, g, a, frame_id='other_imu'),
        imu_msg(0, g, a, sec=0, nanosec=0),
    ]
    harness.publish(bad)
    assert node.messages_received == k_bad + 1 + len(bad)
    ekf = node.navigator.ekf
    assert (list(ekf.pos), list(ekf.vel), ekf.q, node.samples_accepted) == (
        before[0], before[1], before[2], before[4])
    np.testing.assert_array_equal(ekf.cov, before[3])
    assert node.rejection_counts() == {'non_finite': 2, 'time_not_increasing': 2,
                                       'time_outlier': 0, 'time_jump_start': 0,
                                       'beyond_hard_limit': 1,
                                       'invalid_stamp': 1, 'frame_id_changed': 1,
                                       'rate_unknown': 0}
    status, v = harness.latest_diagnostics(
        lambda v: v['messages_received'] == node.messages_received)
    assert v['rejected_total'] == 7 and v['rejected_frame_id_changed'] == 1

    # A gap of 0.5 s in the middle of a later swing.
    k_gap = next(k for k in range(k_bad + 300, len(st_)) if not st_[k] and not st_[k - 1])
    keep = list(range(k_bad + 1, k_gap)) + list(range(k_gap + 50, len(msgs)))
    harness.publish([msgs[k] for k in keep])
    good = list(range(k_bad + 1)) + keep
    ref, ref_nav = reference(node, [stamps[k] for k in good], walk_north.gyro_rad_s[good],
                             walk_north.accel_m_s2[good])
    assert node.gaps == 1 == ref_nav.gaps
    row = {stamps[k]: i for i, k in enumerate(good)}
    last = harness.out['pose'][-1]
    np.testing.assert_allclose(xyz(last.pose.pose.position),
                               enu(ref.position[row[stamp_to_ns(last.header.stamp)]]), atol=1e-9)
    status, v = harness.latest_diagnostics(
        lambda v: v['messages_received'] == node.messages_received)
    assert v['gaps'] == 1 and v['realignments'] == 1 and v['internal_errors'] == 0


def test_gap_warns_and_diagnostics_wait_for_rest_after_it(harness, walk_north):
    """Right after a 0.2 s gap mid-swing the navigator is paused: diagnostics say 'not aligned:
    waiting for rest' and report the gap; no pose is published until the next rest."""
    stamps, msgs = walk_messages(walk_north)
    st_ = walk_north.stance
    k_gap = next(k for k in range(600, len(st_)) if not st_[k] and not st_[k - 1]
                 and not any(st_[k:k + 30]))
    harness.publish(msgs[:k_gap] + msgs[k_gap + 20:k_gap + 25])  # 0.2 s > input.max_gap_s
    n_poses = len(harness.out['pose'])
    status, v = harness.latest_diagnostics(
        lambda v: v['messages_received'] == harness.node.messages_received)
    assert v['gaps'] == 1 and v['aligned'] is False
    assert 'not aligned: waiting for rest' in status.message
    harness.publish(msgs[k_gap + 25:k_gap + 30])
    assert len(harness.out['pose']) == n_poses


# ---------------------------------------------------------------------------------------------
# Stamps: bogus first stamp, time jumps, two publishers


def _navigated_alone(stamps, walk, rate_hz):
    """The state a fresh navigator reaches on the walk alone (times from its first stamp)."""
    nav = Navigator(NavConfig(), rate_hz=rate_hz)
    nav.run(relative_time_s(np.array(stamps), stamps[0]), walk.gyro_rad_s, walk.accel_m_s2)
    return nav.state()


@pytest.mark.parametrize('first_ns', [1, BASE_NS - 3600 * 10**9])
def test_a_bogus_first_stamp_does_not_stop_the_node(harness, walk_north, first_ns):
    """One message stamped 1 ns (or an hour early), then the walk: the node keeps going
    (diagnostics publish, no internal error), counts a forward time jump, and navigates, on
    the real time line: its epoch moves to the real line's first stamp, not 1 ns; only the
    bogus message is lost (held for the rate estimate, then dropped: ``rate_unknown``)."""
    node = harness.node
    stamps, msgs = walk_messages(walk_north)
    g, a = walk_north.gyro_rad_s[0], walk_north.accel_m_s2[0]
    harness.publish([imu_msg(first_ns, g, a)] + msgs)
    n = len(msgs) + 1
    status, v = harness.latest_diagnostics(lambda v: v['messages_received'] == n)
    assert node.internal_errors == 0 and v['internal_errors'] == 0
    assert v['time_jumps'] == 1 and v['time_jump_resets'] == 0
    assert node.rate_hz == pytest.approx(RATE_HZ)
    assert v['aligned'] is True and math.isfinite(v['sigma_parallel_analytic_m'])
    assert len(harness.out['pose']) > 100
    assert n == node.samples_accepted + sum(node.rejection_counts().values())
    assert v['rejected_rate_unknown'] == 1 and v['rejected_total'] == 1
    assert node.epoch_ns == stamps[0]
    state, want = node.navigator.state(), _navigated_alone(stamps, walk_north, node.rate_hz)
    assert state.t_s == want.t_s == (stamps[-1] - stamps[0]) / 1e9
    np.testing.assert_allclose(state.position_m, want.position_m, atol=1e-9)


@pytest.mark.parametrize('batched', [False, True])
def test_stamps_jumping_back_reinitialise_the_navigation_and_say_so(harness, walk_north,
                                                                   batched):
    """A restarted driver: the same walk again with its stamps starting over. The node counts
    the jump, re-initialises (poses restart at the origin), and diagnostics report it; the
    samples held until the jump was confirmed start the new line (none lost: the state at the
    end is a fresh navigator's on the walk), one by one and in batches (`_process_batch`)."""
    from zupt_ros.core import kernel
    from zupt_ros.ros.node import IMU_DRAIN_MAX

    node = harness.node
    node.batch_min_messages = 1 if batched else IMU_DRAIN_MAX + 2
    stamps, msgs = walk_messages(walk_north)
    harness.publish(msgs)
    poses_before = [xyz(p.pose.pose.position) for p in harness.out['pose']]
    harness.publish(msgs)
    status, v = harness.latest_diagnostics(lambda v: v['messages_received'] == 2 * len(msgs))
    assert v['time_jumps'] == 1 and v['time_jump_resets'] == 1
    assert v['rejected_total'] == 0 and node.samples_accepted == 2 * len(msgs)
    assert (node.batched_messages > len(msgs)) == (batched and kernel.available())
    after = [xyz(p.pose.pose.position) for p in harness.out['pose'][len(poses_before):]]
    np.testing.assert_allclose(after[0], [0.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(after[-1], poses_before[-1], atol=0.05)  # the same walk again
    state, want = node.navigator.state(), _navigated_alone(stamps, walk_north, node.rate_hz)
    assert state.t_s == want.t_s
    np.testing.assert_allclose(state.position_m, want.position_m, atol=1e-9)
    assert node.internal_errors == 0


def test_a_jump_back_while_samples_are_held_for_the_rate_drops_them_counted(harness,
                                                                            walk_north):
    """Before the rate is known (samples held): the held samples of the time line left behind
    are dropped as ``rate_unknown``; the new time line is navigated from its first sample."""
    node = harness.node
    _, early = walk_messages(walk_north, first_ns=BASE_NS + 100 * 10**9)
    stamps, msgs = walk_messages(walk_north)
    harness.publish(early[:10] + msgs)
    v = node.diagnostic_values()
    assert v['time_jumps'] == 1 and v['rejected_rate_unknown'] == 10
    assert v['rejected_total'] == 10
    assert node.samples_accepted == len(msgs) and v['aligned'] is True
    assert node.rate_hz == pytest.approx(RATE_HZ)
    state, want = node.navigator.state(), _navigated_alone(stamps, walk_north, node.rate_hz)
    np.testing.assert_allclose(state.position_m, want.position_m, atol=1e-9)


def test_two_publishers_interleaving_on_the_topic_is_an_error(harness, walk_north):
    """Two sensors with the same frame on one topic (the second's clock 10 ms ahead), their
    messages alternating: diagnostics go to ERROR naming the interleaving, counted once."""
    node = harness.node
    second = harness.feeder.create_publisher(Imu, 'imu', 10)
    harness.spin_until(lambda: second.get_subscription_count() >= 1, 'the second publisher')
    stamps, msgs = walk_messages(walk_north)
    _, ahead = walk_messages(walk_north, first_ns=BASE_NS + 10_000_000)
    for k in range(0, len(msgs), 25):
        for m_a, m_b in zip(msgs[k:k + 25], ahead[k:k + 25], strict=True):
            harness.pub.publish(m_a)
            second.publish(m_b)
            harness.sent += 2
        harness.spin_until(lambda: node.messages_received >= harness.sent, 'both publishers')
    status, v = harness.latest_diagnostics(lambda v: v['messages_received'] == harness.sent)
    assert status.level == DiagnosticStatus.ERROR
    assert 'publishers interleave' in status.message
    assert v['interleaving_detections'] == 1
    harness.feeder.destroy_publisher(second)


# ---------------------------------------------------------------------------------------------
# The node and zupt_replay: one input gate, one output policy


def _replay_messages(bag_dir):
    """{topic: [(bag time ns, message)]} of an output bag (rosbags)."""
    from rosbags.highlevel import AnyReader

    from zupt_ros.io import bagio
    out = {}
    with AnyReader([bag_dir], default_typestore=bagio.ros2_typestore()) as reader:
        for conn, t_ns, raw in reader.messages():
            out.setdefault(conn.topic, []).append((t_ns, reader.deserialize(raw, conn.msgtype)))
    return out


def test_the_node_publishes_what_zupt_replay_writes_for_the_same_input(harness, walk_north,
                                                                       tmp_path):
    """The same Imu messages (a 20 s walk with a NaN, a repeated stamp, a zero stamp, a
    foreign frame_id, a value beyond the hard limit and two gyro samples at full scale) go
    to the node over DDS and, as a bag of the same serialized messages, through zupt_replay's
    engine: both reject the same messages for the same reasons and count the same clipped
    axes, and every ~/pose, ~/odom, ~/analytic_pose and ~/stance message of the node equals
    the replay bag's, in order: stamps exactly, frame ids, poses, twists and covariances to
    1e-9."""
    from zupt_ros.cli import replay
    from zupt_ros.io import bagio

    node = harness.node
    stamps, msgs = walk_messages(walk_north)
    st_ = walk_north.stance
    swing = [k for k in range(700, len(st_)) if not st_[k]]
    g, a = walk_north.gyro_rad_s, walk_north.accel_m_s2
    full = node.cfg.imu.gyro_range_rad_s
    clipped = {swing[0]: [g[swing[0], 0], g[swing[0], 1], full],
               swing[40]: [-full, g[swing[40], 1], g[swing[40], 2]]}
    for k, gyro in clipped.items():
        msgs[k] = imu_msg(stamps[k], gyro, a[k])
    k0 = swing[80]
    extra = [
        (k0, imu_msg(stamps[k0] + 1_000_000, [math.nan, 0, 0], a[k0])),
        (k0 + 5, imu_msg(stamps[k0 + 5], g[k0 + 5], a[k0 + 5])),  # repeated stamp
        (k0 + 9, imu_msg(0, g[k0], a[k0], sec=0, nanosec=0)),
        (k0 + 14, imu_msg(stamps[k0 + 14] + 2_000_000, g[k0], a[k0], frame_id='other')),
        (k0 + 20, imu_msg(stamps[k0 + 20] + 3_000_000, [0.0, 80.0, 0.0], a[k0])),
    ]
    sequence = []
    for k, m in enumerate(msgs):
        sequence.append(m)
        sequence += [x for j, x in extra if j == k]
    harness.publish(sequence)
    assert node.messages_received == len(sequence)

    bag = tmp_path / 'input_bag'
    with bagio.BagWriter(bag, storage='mcap') as writer:
        writer.add_topic('/imu', 'sensor_msgs/msg/Imu')
        for i, m in enumerate(sequence):
            writer.write_serialized('/imu', 'sensor_msgs/msg/Imu', serialize_message(m),
                                    BASE_NS + i)
    out = tmp_path / 'replay'
    out.mkdir()
    res = replay.replay_bag(bag, out, node.cfg, write_report=False, exact_predictor=False)
    s = res.summary
    expected = {'non_finite': 1, 'time_not_increasing': 1, 'time_outlier': 0, 'time_jump_start': 0,
                'invalid_stamp': 1, 'frame_id_changed': 1, 'beyond_hard_limit': 1,
                'rate_unknown': 0}
    assert node.rejection_counts() == expected
    assert s['rejections'] == expected  # every message through the same gate, in order
    assert s['clipped'] == node.gate.clipped
    assert (s['clipped']['clipped_gyro_z'], s['clipped']['clipped_gyro_x']) == (1, 1)
    assert s['samples'] == len(sequence)
    v = node.diagnostic_values()
    assert {k: v[k] for k in node.gate.clipped} == s['clipped']
    assert v['rejected_beyond_hard_limit'] == 1 and v['rejected_total'] == 5

    got = _replay_messages(out / replay.OUTPUT_BAG_NAME)
    mine = {'/zupt_node/pose': harness.out['pose'], '/zupt_node/odom': harness.out['odom'],
            '/zupt_node/analytic_pose': harness.out['analytic'],
            '/zupt_node/stance': harness.out['stance'],
            '/zupt_node/walking_direction': harness.out['direction']}
    assert len(mine['/zupt_node/pose']) > 500 and len(mine['/zupt_node/analytic_pose']) > 100
    for topic, live in mine.items():
        offline = got[topic]
        assert len(live) == len(offline), topic
        if topic == '/zupt_node/stance':
            assert [m.data for m in live] == [m.data for _, m in offline]
            continue
        if topic == '/zupt_node/walking_direction':
            for m, (t_ns, r) in zip(live, offline, strict=True):
                assert stamp_to_ns(m.header.stamp) == t_ns
                assert m.header.frame_id == r.header.frame_id == 'odom'
                assert (m.vector.x, m.vector.y, m.vector.z) == pytest.approx(
                    (r.vector.x, r.vector.y, r.vector.z), abs=1e-12)
            continue
        for m, (t_ns, r) in zip(live, offline, strict=True):
            assert stamp_to_ns(m.header.stamp) == t_ns == (
                r.header.stamp.sec * 10**9 + r.header.stamp.nanosec)
            assert m.header.frame_id == r.header.frame_id
            pose_a, pose_b = m.pose, r.pose
            for attr in ('x', 'y', 'z'):
                assert getattr(pose_a.pose.position, attr) == pytest.approx(
                    getattr(pose_b.pose.position, attr), abs=1e-9)
            oa, ob = pose_a.pose.orientation, pose_b.pose.orientation
            np.testing.assert_allclose([oa.x, oa.y, oa.z, oa.w], [ob.x, ob.y, ob.z, ob.w],
                                       rtol=0, atol=1e-9)
            np.testing.assert_allclose(np.array(pose_a.covariance), pose_b.covariance,
                                       rtol=1e-9, atol=1e-15)
            if topic == '/zupt_node/odom':
                assert m.child_frame_id == r.child_frame_id
                ta, tb = m.twist.twist, r.twist.twist
                np.testing.assert_allclose(
                    [ta.linear.x, ta.linear.y, ta.linear.z, ta.angular.x, ta.angular.y,
                     ta.angular.z],
                    [tb.linear.x, tb.linear.y, tb.linear.z, tb.angular.x, tb.angular.y,
                     tb.angular.z], rtol=0, atol=1e-9)
                np.testing.assert_allclose(np.array(m.twist.covariance), r.twist.covariance,
                                           rtol=1e-9, atol=1e-15)


def test_messages_drained_together_are_navigated_as_one_batch_with_the_same_outputs(
        context, walk_north):
    """Messages taken together in one callback are navigated as one batch
    (`ZuptNode._process_batch`, the compiled kernel) from ``batch_min_messages`` on: the same
    input (a walk with a NaN, a repeated stamp, a gyro sample at full scale and a forward time
    jump whose held samples are navigated once it is confirmed) through a node
    that batches every drained set and one that takes each message alone gives the same
    ~/pose, ~/odom, ~/analytic_pose, ~/walking_direction, ~/stance and ~/path messages, in
    order: stamps exactly, values to 1e-9."""
    from zupt_ros.core import kernel
    from zupt_ros.ros.node import IMU_DRAIN_MAX

    stamps, msgs = walk_messages(walk_north)
    st_ = walk_north.stance
    k = [j for j in range(700, len(st_)) if not st_[j]][10]
    g, a = walk_north.gyro_rad_s, walk_north.accel_m_s2
    full = NavConfig().imu.gyro_range_rad_s
    msgs[k] = imu_msg(stamps[k], [g[k, 0], full, g[k, 2]], a[k])
    jump = k + 400  # stamps 5 s ahead from here on: a forward time jump, its held samples
    for j in range(jump, len(stamps)):  # navigated once it is confirmed
        msgs[j] = imu_msg(stamps[j] + 5_000_000_000, g[j], a[j])
    msgs.insert(k + 30, imu_msg(stamps[k + 30] + 1_000_000, [math.nan, 0, 0], a[k]))
    msgs.insert(k + 60, imu_msg(stamps[k + 58], g[k], a[k]))  # repeated stamp
    outputs = []
    for batch_min in (IMU_DRAIN_MAX + 2, 1):  # never batched; every drained set batched
        h = Harness(context)
        try:
            h.node.batch_min_messages = batch_min
            h.publish(msgs)
            assert h.node.gate.clipped['clipped_gyro_y'] == 1
            assert h.node.navigator.time_jumps == 1
            assert h.node.samples_accepted == len(msgs) - 2  # the NaN and the repeated stamp
            outputs.append((h.out, h.node.batched_messages, h.node.rejection_counts(),
                            h.node.internal_errors))
        finally:
            h.close()
    (single, n_single, rej_single, err_single), (batch, n_batch, rej_batch, err_batch) = outputs
    assert n_single == 0 and err_single == err_batch == 0
    if kernel.available():
        assert n_batch > 0.9 * len(msgs)  # all but those before the rate was known
    assert rej_single == rej_batch and rej_batch['non_finite'] == 1
    assert rej_batch['time_not_increasing'] == 1
    assert len(single['pose']) > 500 and len(single['analytic']) > 100
    assert len(single['path']) > 10
    for name in ('pose', 'analytic', 'odom', 'direction', 'stance', 'path'):
        assert len(single[name]) == len(batch[name]), name
        for m1, m2 in zip(single[name], batch[name], strict=True):
            if name == 'stance':
                assert m1.data == m2.data
                continue
            assert m1.header.stamp == m2.header.stamp and m1.header.frame_id == (
                m2.header.frame_id)
            np.testing.assert_allclose(_numbers(m1), _numbers(m2), rtol=1e-9, atol=1e-12)


def _numbers(msg) -> list:
    """Every float of an output message (pose, covariances, twist, vector, path poses)."""
    if isinstance(msg, Vector3Stamped):
        return [msg.vector.x, msg.vector.y, msg.vector.z]
    if isinstance(msg, Path):
        return [c for ps in msg.poses for c in (
            ps.pose.position.x, ps.pose.position.y, ps.pose.position.z,
            ps.pose.orientation.x, ps.pose.orientation.y, ps.pose.orientation.z,
            ps.pose.orientation.w)]
    p = msg.pose
    out = [p.pose.position.x, p.pose.position.y, p.pose.position.z, p.pose.orientation.x,
           p.pose.orientation.y, p.pose.orientation.z, p.pose.orientation.w, *p.covariance]
    if isinstance(msg, Odometry):
        tw = msg.twist
        out += [tw.twist.linear.x, tw.twist.linear.y, tw.twist.linear.z, tw.twist.angular.x,
                tw.twist.angular.y, tw.twist.angular.z, *tw.covariance]
    return out


# ---------------------------------------------------------------------------------------------
# Services and parameters


def test_reset_service_restarts_at_origin_with_the_runtime_heading(harness, walk_north):
    """alignment.initial_yaw_deg (ENU yaw, REP-103: counter-clockwise from odom +x; the default
    90 makes the walk go north, +y) set to 0 at run time + ~/reset: the node waits for the
    next rest, restarts at the origin and uses the new heading: the same walk (sensor x
    forward) now goes along +x of odom (east)."""
    node = harness.node
    _, msgs = walk_messages(walk_north)
    harness.publish(msgs)
    first_run = [xyz(p.pose.pose.position) for p in harness.out['pose']]
    assert first_run[-1][1] == pytest.approx(walk_north.position_m[-1, 0], abs=0.1)  # north
    result = node.set_parameters([Parameter('alignment.initial_yaw_deg', value=0.0)])[0]
    assert result.successful, result.reason
    assert harness.reset_client.wait_for_service(timeout_sec=10.0)
    future = harness.reset_client.call_async(Trigger.Request())
    harness.spin_until(future.done, 'the ~/reset response')
    assert future.result().success
    assert 'heading 0 deg' in future.result().message
    assert node.last_state is None and not node.navigator.aligned
    n_before = len(harness.out['pose'])
    _, msgs2 = walk_messages(walk_north, first_ns=BASE_NS + 100 * 10**9)
    harness.publish(msgs2)
    poses = harness.out['pose'][n_before:]
    first, last = xyz(poses[0].pose.pose.position), xyz(poses[-1].pose.pose.position)
    np.testing.assert_allclose(first, [0.0, 0.0, 0.0], atol=1e-9)
    assert last[0] == pytest.approx(walk_north.position_m[-1, 0], abs=0.1)
    assert abs(last[1]) < 0.05


def test_every_schema_key_is_declared_with_descriptor(harness):
    """Every key of parameter_schema() is a parameter with its type, unit in the description,
    FloatingPointRange / IntegerRange from min/max and the read-only flag."""
    node = harness.node
    for key, meta in parameter_schema().items():
        assert node.has_parameter(key), key
        d = node.describe_parameter(key)
        assert meta['description'] in d.description
        if meta.get('unit'):
            assert f"[{meta['unit']}]" in d.description
        assert d.read_only == bool(meta.get('read_only'))
        if key not in ('node.diagnostics_period_s', 'node.stale_timeout_s'):  # set by the harness
            assert node.get_parameter(key).value == meta['default']
        if isinstance(meta['default'], float) and meta['min'] is not None:
            r = d.floating_point_range[0]
            assert (r.from_value, r.to_value) == (meta['min'], meta['max'])
        if isinstance(meta['default'], int) and not isinstance(meta['default'], bool) \
                and meta['min'] is not None:
            r = d.integer_range[0]
            assert (r.from_value, r.to_value) == (meta['min'], meta['max'])
    states = node.describe_parameter('filter.states').integer_range[0]
    assert states.step == 6  # only 9 or 15


def test_runtime_parameter_changes_are_validated(context):
    """set_parameters refuses out-of-range, wrong-choice, cross-field and read-only values
    with a reason, and accepts valid ones (node.* apply at once)."""
    h = Harness(context, **{'filter.states': 9, 'alignment.rest_s': 1.0})
    node = h.node

    def set_(name, value):
        return node.set_parameters([Parameter(name, value=value)])[0]

    try:
        arw = node.get_parameter('imu.gyro_arw_deg_rt_h').value
        r = set_('imu.gyro_arw_deg_rt_h', -1.0)
        assert not r.successful and 'out of range' in r.reason
        r = set_('detector.type', 'no_such_detector')
        assert not r.successful and 'detector.type' in r.reason
        r = set_('alignment.min_rest_s', 5.0)  # > alignment.rest_s = 1
        assert not r.successful and 'min_rest_s' in r.reason
        r = set_('filter.states', 15)
        assert not r.successful and 'read-only' in r.reason
        r = set_('zupt.zaru', True)  # needs 15 states
        assert not r.successful and 'zaru' in r.reason
        assert node.get_parameter('imu.gyro_arw_deg_rt_h').value == arw
        assert node.cfg.imu.gyro_arw_deg_rt_h == arw
        r = set_('node.publish_rate_hz', 10.0)
        assert r.successful and node.cfg.node.publish_rate_hz == 10.0
        assert node._publish_period_ns == 100_000_000
    finally:
        h.close()


def test_out_of_range_override_at_construction_is_a_clear_config_error(context):
    """A parameter override outside its range (as from a params file) raises ConfigError
    naming the key, the value and the allowed range; cross-field violations too."""
    with pytest.raises(ConfigError, match=r'imu\.gyro_arw_deg_rt_h = -2\.0 .*\[0\.0, 1000\.0\]'):
        ZuptNode(context=context,
                 parameter_overrides=[Parameter('imu.gyro_arw_deg_rt_h', value=-2.0)])
    with pytest.raises(ConfigError, match='min_rest_s'):
        ZuptNode(context=context,
                 parameter_overrides=[Parameter('alignment.min_rest_s', value=3.0)])
    with pytest.raises(ConfigError, match='node.publish_rate_hz must be a number'):
        ZuptNode(context=context,
                 parameter_overrides=[Parameter('node.publish_rate_hz', value='fast')])
    with pytest.raises(ConfigError, match='node.path_length must be an integer, got 2.5'):
        ZuptNode(context=context, parameter_overrides=[Parameter('node.path_length', value=2.5)])
    with pytest.raises(ConfigError, match="unknown parameter 'bogus.x'"):
        ZuptNode(context=context, parameter_overrides=[Parameter('bogus.x', value=1)])


def test_overrides_follow_the_core_number_rule(context):
    """As in NavConfig.from_yaml: an integer for a float parameter is that float, a whole
    float for an integer parameter is that integer; the declared parameter has the schema's
    type."""
    node = ZuptNode(context=context, parameter_overrides=[
        Parameter('node.publish_rate_hz', value=100), Parameter('node.path_length', value=1e2)])
    try:
        assert node.cfg.node.publish_rate_hz == 100.0 and node.cfg.node.path_length == 100
        assert node.get_parameter('node.publish_rate_hz').type_ == Parameter.Type.DOUBLE
        assert node.get_parameter('node.path_length').type_ == Parameter.Type.INTEGER
    finally:
        node.destroy_node()


def test_params_file_read_by_rcl_gives_the_same_values_as_from_yaml(tmp_path):
    """A params file with ``1`` for a float key and ``1e2`` for an integer key, parsed by rcl
    (rclpy.init --params-file), configures the node exactly as NavConfig.from_yaml reads it."""
    from zupt_ros.core.config import NavConfig
    path = tmp_path / 'p.yaml'
    path.write_text('zupt_node:\n  ros__parameters:\n    zupt:\n      sigma_mps: 1\n'
                    '    node:\n      path_length: 1e2\n      publish_rate_hz: 1e2\n')
    ctx = rclpy.Context()
    rclpy.init(context=ctx, args=['--ros-args', '--params-file', str(path)])
    try:
        node = ZuptNode(context=ctx)
        try:
            assert node.cfg == NavConfig.from_yaml(path)
            assert node.cfg.node.path_length == 100 and node.cfg.zupt.sigma_mps == 1.0
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


def test_publish_on_stance_and_bounded_path(context, walk_north):
    """node.publish_on_stance adds a pose at every stance onset (here with a 0.1 Hz grid, so
    almost all poses are onsets); ~/path keeps only the last node.path_length footfalls."""
    h = Harness(context, **{'node.publish_on_stance': True, 'node.publish_rate_hz': 0.1,
                            'node.path_length': 5})
    try:
        stamps, msgs = walk_messages(walk_north)
        h.publish(msgs)
        ref, _ = reference(h.node, stamps, walk_north.gyro_rad_s, walk_north.accel_m_s2)
        st_ = ref.stance.tolist()
        a0 = int(np.argmax(ref.aligned))
        onsets = {stamps[k] for k in range(a0 + 1, len(st_)) if st_[k] and not st_[k - 1]}
        pose_stamps = {stamp_to_ns(p.header.stamp) for p in h.out['pose']}
        assert onsets <= pose_stamps
        assert len(pose_stamps - onsets) <= 3  # the alignment pose and the 10 s grid ticks
        last_path = h.out['path'][-1]
        assert len(last_path.poses) == 5
        assert [stamp_to_ns(p.header.stamp) for p in last_path.poses] == sorted(onsets)[-5:]
    finally:
        h.close()


def test_path_memory_stops_growing_once_path_length_footfalls_are_kept(context):
    """~/path is what made the node's RSS creep in a 50-min soak (+3 MB, about 55 footfalls a
    minute until 2000 are kept): its Python memory grows with the footfalls up to
    node.path_length, then not at all (tracemalloc: the footfalls after the first path_length
    add less than 2 % of what the first path_length did)."""
    import gc
    import tracemalloc
    from types import SimpleNamespace
    length = 300
    node = ZuptNode(context=context, parameter_overrides=[
        Parameter('node.path_length', value=length)])
    rng = np.random.default_rng(3)

    def footfalls(k0, n):
        for k in range(k0, k0 + n):
            node._append_path(SimpleNamespace(stamp_ns=np.array([BASE_NS + k * 10**9]),
                                              position_m=rng.normal(size=(1, 3)),
                                              orientation_xyzw=rng.normal(size=(1, 4))))
    try:
        footfalls(0, 5)  # first-use allocations (encoders, publisher buffers)
        gc.collect()
        tracemalloc.start()
        start = tracemalloc.get_traced_memory()[0]
        footfalls(5, length)
        gc.collect()
        full = tracemalloc.get_traced_memory()[0]
        footfalls(5 + length, 3 * length)
        gc.collect()
        after = tracemalloc.get_traced_memory()[0]
        tracemalloc.stop()
        assert len(node._path) == length
        assert [p[0] for p in node._path] == [BASE_NS + k * 10**9
                                              for k in range(5 + 3 * length, 5 + 4 * length)]
        assert full - start > 100 * length  # each kept footfall holds ~0.5 kB
        assert after - full < 0.02 * (full - start), (start, full, after)
    finally:
        node.destroy_node()


def test_nominal_rate_is_used_without_buffering(context, walk_north):
    """With input.nominal_rate_hz > 0 the navigator is built at the first sample with that
    rate, and diagnostics warn when the measured input rate is below 90 % of it."""
    h = Harness(context, **{'input.nominal_rate_hz': 200.0, 'node.diagnostics_period_s': 0.05})
    try:
        _, msgs = walk_messages(walk_north)
        h.publish(msgs[:1])
        assert h.node.navigator is not None and h.node.rate_hz == 200.0
        h.publish(msgs[1:300])
        status, v = h.latest_diagnostics(lambda v: v['messages_received'] == 300)
        assert 'input rate below configured' in status.message
        assert v['input_rate_hz'] == pytest.approx(100.0)
    finally:
        h.close()


# ---------------------------------------------------------------------------------------------
# Property: no Imu message can break the node


@pytest.fixture(scope='module')
def fuzz_harness(context):
    h = Harness(context, **{'alignment.rest_s': 0.2, 'alignment.min_rest_s': 0.1,
                            'node.diagnostics_period_s': 60.0})
    yield h
    h.close()


_REST_GYRO = (0.0, 0.0, 0.0)
_REST_ACCEL = (0.0, 0.0, -9.80665)
_values_st = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, 1e308, -1e308, 5e-324, 150.0, -30.0]))
_stamp_st = st.one_of(
    st.sampled_from(['next', 'next', 'next', 'same', 'back', 'gap', 'zero', 'negative']),
    st.tuples(st.integers(-2**31, 2**31 - 1), st.integers(0, 2**32 - 1)))
_message_st = st.tuples(_stamp_st, st.lists(_values_st, min_size=6, max_size=6),
                        st.one_of(st.just('imu_link'), st.text(st.characters(codec='utf-8'),
                                                               max_size=6)))
_sequence_st = st.lists(st.one_of(_message_st, st.just('rest')), min_size=1, max_size=14)


def _finite_pose(pose_with_cov):
    p, o = pose_with_cov.pose.position, pose_with_cov.pose.orientation
    return all(math.isfinite(c) for c in (p.x, p.y, p.z, o.x, o.y, o.z, o.w)) and all(
        math.isfinite(c) for c in pose_with_cov.covariance)


_fuzz_clock = {'ns': BASE_NS}


@settings(max_examples=40, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(sequence=_sequence_st)
def test_random_and_adversarial_imu_messages_never_break_the_node(fuzz_harness, sequence):
    """Random sequences of NaN/inf/huge values, zero, negative, repeated, backwards and random
    stamps, random frame_ids, mixed with blocks of valid rest (so the node aligns and
    publishes): the callback never raises (internal_errors stays 0), every message is counted
    as accepted or rejected, and every published pose, odometry and path is finite."""
    h = fuzz_harness
    node = h.node
    node.reset()
    for kind in ('pose', 'analytic', 'odom', 'path'):
        h.out[kind].clear()
    _fuzz_clock['ns'] += 100 * 10**9
    msgs = []
    for item in sequence:
        clock = _fuzz_clock['ns']
        if item == 'rest':
            for _ in range(25):
                clock += STEP_NS
                msgs.append(imu_msg(clock, _REST_GYRO, _REST_ACCEL))
            _fuzz_clock['ns'] = clock
            continue
        stamp, values, frame_id = item
        sec = nanosec = None
        if stamp == 'next':
            clock += STEP_NS
        elif stamp == 'back':
            clock -= STEP_NS
        elif stamp == 'gap':
            clock += 10**9
        elif stamp == 'zero':
            sec, nanosec = 0, 0
        elif stamp == 'negative':
            sec, nanosec = -5, 0
        elif isinstance(stamp, tuple):
            sec, nanosec = stamp
        if stamp in ('next', 'back', 'gap'):
            _fuzz_clock['ns'] = clock
        msgs.append(imu_msg(clock, values[:3], values[3:], frame_id, sec=sec, nanosec=nanosec))
    received_before = node.messages_received
    rejected_before = node.rejection_counts()
    h.sent = node.messages_received
    h.publish(msgs)
    assert node.internal_errors == 0
    assert node.messages_received - received_before == len(msgs)
    assert node.messages_received == (node.samples_accepted + node.pending_samples
                                      + sum(node.rejection_counts().values()))
    event(f"published poses: {'yes' if h.out['pose'] else 'no'}")
    event(f"rejections: {'yes' if node.rejection_counts() != rejected_before else 'no'}")
    for m in h.out['pose'] + h.out['analytic']:
        assert _finite_pose(m.pose)
    for m in h.out['odom']:
        assert _finite_pose(m.pose)
        t = m.twist.twist
        assert all(math.isfinite(c) for c in (t.linear.x, t.linear.y, t.linear.z,
                                              t.angular.x, t.angular.y, t.angular.z))
        assert all(math.isfinite(c) for c in m.twist.covariance)
    for m in h.out['path']:
        assert all(math.isfinite(ps.pose.position.x + ps.pose.position.y + ps.pose.position.z)
                   for ps in m.poses)
    status = node.diagnostic_status()
    assert not any(math.isinf(float(kv.value)) for kv in status.values
                   if kv.value not in ('true', 'false'))


# ---------------------------------------------------------------------------------------------
# ROS conventions (issue 12) and health (issue 11): frames, QoS, TF, stale input, rate, logging


def test_child_frame_follows_the_imu_frame_id_unless_frames_body_is_set(context, walk_north):
    """~/odom's child_frame_id (the twist's frame) is the IMU messages' frame_id; the
    parameter frames.body overrides it."""
    _, msgs = walk_messages(walk_north, frame_id='left_foot_imu')
    for overrides, child in (({}, 'left_foot_imu'), ({'frames.body': 'left_foot'}, 'left_foot')):
        h = Harness(context, **overrides)
        try:
            h.publish(msgs[:300])
            assert h.out['odom'], 'no odometry published'
            assert {m.child_frame_id for m in h.out['odom']} == {child}
            assert {m.header.frame_id for m in h.out['odom']} == {'odom'}
        finally:
            h.close()


def _qos_case(context, msgs, reliable):
    """A node with input.reliable = ``reliable`` on a topic of its own, fed 50 messages by a
    reliable and 50 by a best-effort publisher; returns {publisher reliability: messages the
    node heard} after checking its subscription's offered QoS."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    node = ZuptNode(context=context, cli_args=['--ros-args', '-r', 'imu:=qos_test_imu'],
                    parameter_overrides=[Parameter('input.reliable', value=reliable)])
    feeder = rclpy.create_node('zupt_qos_feeder', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(feeder)

    def spin_until(predicate, what):
        end = time.monotonic() + TIMEOUT_S
        while not predicate():
            if time.monotonic() > end:
                pytest.fail(f'timed out waiting for {what}', pytrace=False)
            executor.spin_once(timeout_sec=0.02)
    try:
        assert node._imu_sub.topic_name == '/qos_test_imu'
        infos = node.get_subscriptions_info_by_topic('/qos_test_imu')
        assert [i.qos_profile.reliability for i in infos] == [
            ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT]
        heard = {}
        for kind in (ReliabilityPolicy.RELIABLE, ReliabilityPolicy.BEST_EFFORT):
            pub = feeder.create_publisher(Imu, 'qos_test_imu',
                                          QoSProfile(depth=100, reliability=kind))
            compatible = kind == ReliabilityPolicy.RELIABLE or not reliable
            if compatible:
                spin_until(lambda p=pub: p.get_subscription_count() == 1, f'{kind.name} match')
            else:  # a best-effort writer never matches a reliable reader: give it time
                for _ in range(100):
                    executor.spin_once(timeout_sec=0.02)
                assert pub.get_subscription_count() == 0
            before = node.messages_received
            for m in msgs[:50]:
                pub.publish(m)
            msgs = msgs[50:]
            if compatible:
                spin_until(lambda b=before: node.messages_received == b + 50,
                           f'50 messages of the {kind.name} publisher')
            else:
                for _ in range(50):
                    executor.spin_once(timeout_sec=0.02)
            heard[kind] = node.messages_received - before
        return heard
    finally:
        executor.shutdown()
        node.destroy_node()
        feeder.destroy_node()


def test_input_qos_is_best_effort_by_default_and_reliable_with_input_reliable(context,
                                                                           walk_north):
    """Over real DDS: by default the IMU subscription is best effort and hears a best-effort
    driver and a reliable publisher alike; with input.reliable (lossless replay) it is
    reliable, hears a reliable publisher and, as DDS rules say, not a best-effort one."""
    from rclpy.qos import ReliabilityPolicy

    _, msgs = walk_messages(walk_north)
    reliable, best_effort = ReliabilityPolicy.RELIABLE, ReliabilityPolicy.BEST_EFFORT
    assert _qos_case(context, msgs, False) == {reliable: 50, best_effort: 50}
    assert _qos_case(context, msgs, True) == {reliable: 50, best_effort: 0}


def test_tf_odom_to_child_frame_where_tf2_msgs_is_importable(context, walk_north, capfd):
    """node.publish_tf (default true): where tf2_msgs imports, each ~/pose comes with the
    transform odom -> child frame holding the same position and orientation; where it does
    not (the PyPI set-up), the node says so once at start and runs on."""
    from zupt_ros.ros import node as node_module

    h = Harness(context)
    try:
        _, msgs = walk_messages(walk_north)
        if node_module.TFMessage is None:
            assert h.node._tf_pub is None
            h.publish(msgs[:300])
            err = capfd.readouterr().err
            assert err.count('no TF broadcast, tf2_msgs is not importable') == 1
            assert h.out['pose']
            return
        got = []
        h.feeder.create_subscription(node_module.TFMessage, '/tf', got.append, 10000)
        h.spin_until(lambda: h.node._tf_pub.get_subscription_count() >= 1, 'the /tf match')
        h.publish(msgs[:300])
        assert len(got) == len(h.out['pose'])
        for tf, pose in zip(got, h.out['pose'], strict=True):
            (t,) = tf.transforms
            assert (t.header.frame_id, t.child_frame_id) == ('odom', 'imu_link')
            assert t.header.stamp == pose.header.stamp
            p = pose.pose.pose.position
            assert (t.transform.translation.x, t.transform.translation.y) == (p.x, p.y)
    finally:
        h.close()


def test_stale_input_is_flagged_at_once_and_diagnostics_run_under_sim_time_without_clock(
        context, walk_north):
    """use_sim_time with nothing on /clock: the diagnostics still come (a steady-clock timer).
    With a 60 s diagnostics period, a stream that stops is reported as stale (ERROR) after
    node.stale_timeout_s by the health check, without waiting for the period."""
    _, msgs = walk_messages(walk_north)
    h = Harness(context, **{'use_sim_time': True, 'node.diagnostics_period_s': 0.05})
    try:
        assert h.node.get_parameter('use_sim_time').value is True
        h.publish(msgs[:50])
        status, _ = h.latest_diagnostics(lambda v: v['messages_received'] == 50)
        assert 'not aligned' in status.message
    finally:
        h.close()
    h = Harness(context, **{'node.diagnostics_period_s': 60.0, 'node.stale_timeout_s': 0.3})
    try:
        h.out['diag'].clear()
        h.publish(msgs[:300])
        h.spin_until(lambda: h.out['diag'], 'the stale report')
        (status,) = h.out['diag'][0].status  # the only one: the period is 60 s
        assert _values(status)['messages_received'] == 300
        assert status.level == DiagnosticStatus.ERROR
        assert 'input stale: no IMU message for' in status.message
        assert '(node.stale_timeout_s = 0.3 s)' in status.message
    finally:
        h.close()


def test_rate_health_warns_when_messages_are_lost(context, walk_north):
    """Like FrequencyStatus, in stamp time: over a diagnostics window, the accepted samples per
    second of their stamps against the learned rate (100 Hz). The complete stream is OK; with
    every third message lost (about 67 Hz) the status warns with both rates."""
    _, msgs = walk_messages(walk_north)
    h = Harness(context, **{'node.diagnostics_period_s': 60.0})
    try:
        node = h.node
        h.publish(msgs[:400])
        node.publish_diagnostics()  # the window starts here
        h.publish(msgs[400:800])
        status = node.diagnostic_status()
        v = _values(status)
        assert status.level == DiagnosticStatus.OK, status.message
        assert v['stamp_rate_hz'] == pytest.approx(100.0, rel=1e-6)
        assert v['expected_rate_hz'] == pytest.approx(100.0)
        node.publish_diagnostics()
        lossy = [m for k, m in enumerate(msgs[800:1400]) if k % 3 != 2]
        h.publish(lossy)
        status = node.diagnostic_status()
        v = _values(status)
        assert v['stamp_rate_hz'] == pytest.approx(400 / 5.99, rel=0.01)
        assert status.level == DiagnosticStatus.WARN
        assert 'below the expected 100.0 Hz (messages lost?)' in status.message
        assert v['gaps'] == 0 and v['rejected_total'] == 0
    finally:
        h.close()


def test_rejections_are_all_counted_but_logged_at_most_once_per_period(context, capfd):
    """300 rejected messages (NaN): every one counted, one warning line (the node keeps its
    own last-logged time instead of calling rclpy's throttled logger per message)."""
    from zupt_ros.ros.node import REJECTION_LOG_PERIOD_S

    assert REJECTION_LOG_PERIOD_S >= 1.0
    h = Harness(context)
    try:
        capfd.readouterr()
        bad = [imu_msg(BASE_NS + k * STEP_NS, (math.nan, 0, 0), (0, 0, -9.8)) for k in range(300)]
        h.publish(bad)
        assert h.node.rejection_counts()['non_finite'] == 300
        err = capfd.readouterr().err
        assert err.count('rejected IMU message: non_finite') == 1
    finally:
        h.close()


def test_after_a_gap_the_node_is_degraded_until_the_next_stance(context, walk_north):
    """A 5 s gap mid-walk (input.max_gap_s 0.1 s): after the re-alignment the diagnostics say
    'degraded' and the published position covariance has grown by the gap's bound; the flag
    clears at the next stance after a swing."""
    stamps, msgs = walk_messages(walk_north)
    st_ = walk_north.stance
    h = Harness(context, **{'node.diagnostics_period_s': 0.05})
    try:
        k_gap = next(k for k in range(800, len(st_)) if not st_[k] and not st_[k - 1])
        h.publish(msgs[:k_gap])
        cov_before = np.array(h.out['pose'][-1].pose.covariance).reshape(6, 6)
        shifted = [imu_msg(s + 5 * 10**9, g, a) for s, g, a in zip(
            stamps[k_gap:], walk_north.gyro_rad_s[k_gap:], walk_north.accel_m_s2[k_gap:],
            strict=True)]
        # Stamps 5 s ahead are a forward time jump: the gate confirms it with
        # JUMP_CONFIRM_SAMPLES consecutive samples (the first ones held until then, then
        # navigated with it: none lost), then the navigator sees the gap.
        nav, k = h.node.navigator, JUMP_CONFIRM_SAMPLES
        h.publish(shifted[:k])
        assert nav.gaps == 1 and not nav.aligned and nav.degraded
        counts = h.node.rejection_counts()
        assert sum(counts.values()) == 0 and h.node.samples_accepted == k_gap + k
        assert h.node.gate.time_jumps == 1
        while not nav.aligned and k < 200:  # until the re-alignment at the next rest
            h.publish(shifted[k:k + 2])
            k += 2
        assert nav.aligned and nav.degraded and 0 < k < 200
        status, v = h.latest_diagnostics(lambda v: v['aligned'] and v['gaps'] == 1)
        assert v['degraded'] is True and 'degraded: position covariance grown' in status.message
        cov_after = np.array(h.out['pose'][-1].pose.covariance).reshape(6, 6)
        assert cov_after[0, 0] - cov_before[0, 0] >= (3.0 * 5.0) ** 2 / 4.0
        h.publish(shifted[k:k + 150])  # more than a stride
        assert nav.gaps == 1 and not nav.degraded
        status, v = h.latest_diagnostics(lambda v: not v['degraded'])
        assert 'degraded' not in status.message
    finally:
        h.close()


def test_a_renamed_node_keeps_its_parameters_from_a_wildcard_file(context, tmp_path):
    """config/zupt.yaml is keyed /**: a node renamed left_foot (as in two_feet.launch.py) gets
    the file's values; a file keyed zupt_node would not reach it."""
    from zupt_ros.core.config import default_yaml

    for key, applies in (('/**', True), ('zupt_node', False)):
        path = tmp_path / f'p{applies}.yaml'
        path.write_text(default_yaml(key).replace('sigma_mps: 0.05', 'sigma_mps: 0.02'))
        node = ZuptNode(context=context, cli_args=['--ros-args', '-r', '__node:=left_foot',
                                                   '--params-file', str(path)])
        try:
            assert node.get_name() == 'left_foot'
            assert node.cfg.zupt.sigma_mps == (0.02 if applies else 0.05)
        finally:
            node.destroy_node()


# ---------------------------------------------------------------------------------------------
# Holding the IMU messages between publication ticks (`ZuptNode.imu_hold_until_ns`)


def _fed_node(context, walk, **overrides):
    """A ZuptNode (100 Hz nominal, no executor) and ``walk``'s messages, serialized, with
    reception times (system clock, ns) paced as their stamps, ending 10 s ago: a live stream
    handed over by the spin (each message "waited" seconds, which counts only against a hold
    offered; see the tests)."""
    params = [Parameter('input.nominal_rate_hz', value=RATE_HZ)] + [
        Parameter(k, value=v) for k, v in overrides.items()]
    node = ZuptNode(context=context, parameter_overrides=params)
    stamps, msgs = walk_messages(walk)
    t0 = time.time_ns() - 10**10 - (stamps[-1] - stamps[0])
    return node, [serialize_message(m) for m in msgs], [t0 + s - stamps[0] for s in stamps]


def test_hold_ends_a_margin_before_the_next_tick_message_is_due(context, walk_north):
    """No hold before alignment; once aligned, the hold ends where the next tick's message is
    due (its stamp's distance from the last message's, after that message's reception) less
    `HOLD_MARGIN_NS`; never with node.publish_on_stance (a stance onset publishes a pose) or
    node.hold_between_ticks false, nor while messages come faster than their stamps say (a
    replay faster than real time)."""
    from zupt_ros.ros.node import HOLD_MARGIN_NS
    node, raw, received = _fed_node(context, walk_north)
    try:
        assert node.imu_hold_until_ns() == 0
        node._process(raw[0], received[0])
        assert not node.navigator.aligned and node.imu_hold_until_ns() == 0
        for m, r in zip(raw[1:400], received[1:400], strict=True):
            node._process(m, r)
        assert node.navigator.aligned and node.poses_published > 0
        received_ns, stamp_ns = node._hold_ref
        assert (received_ns, stamp_ns) == (received[399], node.last_stamp_ns)
        due_ns = received_ns + (node.schedule.next_tick_ns - stamp_ns)
        assert 0 < node.schedule.next_tick_ns - stamp_ns <= node.schedule.period_ns
        assert node.imu_hold_until_ns() == due_ns - HOLD_MARGIN_NS
        _process_twice_as_fast(node, raw, received, 400, 500)
        assert node.imu_hold_until_ns() == 0
    finally:
        node.destroy_node()
    for setting in ('node.publish_on_stance', True), ('node.hold_between_ticks', False):
        node, raw, received = _fed_node(context, walk_north, **dict([setting]))
        try:
            for m, r in zip(raw[:400], received[:400], strict=True):
                node._process(m, r)
            assert node.navigator.aligned and node.poses_published > 0
            assert node.imu_hold_until_ns() == 0
        finally:
            node.destroy_node()


def _process_twice_as_fast(node, raw, received, k0: int, k1: int) -> None:
    """Hand the node messages k0..k1-1 received from now on at twice the pace of their stamps
    (a replay faster than real time)."""
    fast = time.time_ns()
    for k in range(k0, k1):
        node._process(raw[k], fast + (received[k] - received[k0]) // 2)


def test_tick_prediction_for_the_housekeeping_with_and_without_holding(context, walk_north):
    """`imu_tick_due_ns` (what `fast_spin.spin` puts its housekeeping after): 0 before
    alignment; once aligned, the next tick message's predicted reception, with
    node.hold_between_ticks true or false; 0 while messages come faster than their stamps."""
    for hold in True, False:
        node, raw, received = _fed_node(context, walk_north, **{'node.hold_between_ticks': hold})
        try:
            node._process(raw[0], received[0])
            assert not node.navigator.aligned and node.imu_tick_due_ns() == 0
            for m, r in zip(raw[1:400], received[1:400], strict=True):
                node._process(m, r)
            assert node.navigator.aligned and node.poses_published > 0
            due_ns = received[399] + (node.schedule.next_tick_ns - node.last_stamp_ns)
            assert node.imu_tick_due_ns() == due_ns > received[399]
            _process_twice_as_fast(node, raw, received, 400, 500)
            assert node.imu_tick_due_ns() == 0
        finally:
            node.destroy_node()


def test_a_tick_message_held_too_long_widens_the_margin_a_late_one_does_not(context,
                                                                           walk_north):
    """A tick message received before the offered hold's end that waited more than
    `DRAIN_FRESH_NS` doubles the margin (up to the publication period); one that waited as
    long but was received after the hold's end (preempted, not held) leaves it; one on time
    takes 1/64 of `HOLD_MARGIN_NS` off."""
    from zupt_ros.ros.node import HOLD_MARGIN_NS
    node, raw, received = _fed_node(context, walk_north)
    try:
        for m, r in zip(raw[:400], received[:400], strict=True):
            node._process(m, r)
        k = 400

        def feed_until_pose(shift_ns=0):
            nonlocal k
            poses = node.poses_published
            while node.poses_published == poses:
                node._process(raw[k], received[k] + shift_ns)
                k += 1
        node._hold_end_ns = 0  # no hold offered: the (10 s) wait was not the hold's
        feed_until_pose()
        assert node._hold_margin_ns == HOLD_MARGIN_NS
        node._hold_end_ns = time.time_ns() + 10**9  # received before the hold's end
        feed_until_pose()
        assert node._hold_margin_ns == 2 * HOLD_MARGIN_NS
        for _ in range(5):
            feed_until_pose()
        assert node._hold_margin_ns == node.schedule.period_ns  # no hold any more
        assert node.imu_hold_until_ns() <= node._hold_ref[0]
        feed_until_pose(time.time_ns() - received[k])  # on time: received now
        assert node._hold_margin_ns == node.schedule.period_ns - HOLD_MARGIN_NS // 64
    finally:
        node.destroy_node()
