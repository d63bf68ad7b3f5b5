"""Adversarial input, end to end: no IMU input can stop, freeze or fool the navigation.

Generated message sequences (hypothesis) are a simulated walk (100 Hz, epoch stamps) with
faults injected: NaN / inf values, values beyond the hard limits, saturated and all-zero
accelerometer runs, repeated (stale) and duplicated stamps, bursts on one stamp, small steps
back, single stamps in the far future or past, time jumps back or forward that stay, gaps,
zero and negative stamps, foreign frame ids, a second publisher interleaving, a bogus first
stamp, all-zero stamps and one-message streams. Every case of issue 11 is an explicit
`example`. Each sequence goes through:

- the `Navigator` (header rules of the gate, then `run` in random chunks; and sample by sample
  with `feed`): no exception escapes (a first chunk without a plausible rate is refused with
  `RateUnknownError` before anything is consumed); the state is finite and P symmetric
  positive semi-definite; accepted + rejected (per reason) == messages; the outputs of the
  rows before the first fault equal those of the clean prefix (1e-9);
- `replay_bag` of a real bag file (rosbags, mcap) holding the messages in recorded order: it
  succeeds with the same counters as the Navigator, one CSV row per message, finite output,
  the clean prefix intact, or it refuses the bag with a one-line `BagError` (no usable sample,
  no rate, all at full scale), never anything else;
- the in-process `ZuptNode` over real rclpy / DDS (a few sequences: it is slow): no internal
  error, every message counted once, every published pose finite, the poses published before
  the fault equal the clean prefix's, diagnostics computed without error.

Over one run of this file the generated sequences hold well over 10,000 messages.
"""

import math

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseWithCovarianceStamped
from hypothesis import HealthCheck, Phase, example, given, settings
from hypothesis import strategies as st
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu

from zupt_ros.cli import replay
from zupt_ros.core.config import NavConfig
from zupt_ros.core.pipeline import Navigator, RateUnknownError
from zupt_ros.core.sim import simulate_walk
from zupt_ros.io import bagio
from zupt_ros.ros import frames
from zupt_ros.ros.node import ZuptNode, ns_to_stamp, stamp_to_ns

RATE_HZ = 100.0
STEP_NS = 10_000_000
BASE_NS = 1_700_000_000 * 10**9
WALK = simulate_walk(6, rate_hz=RATE_HZ, seed=11)
N_WALK = WALK.t_s.size
CFG = NavConfig()
#: No shrinking: on this loaded machine a failure is reported as generated, at once.
FAST = (Phase.explicit, Phase.generate)

#: (kind, where as a fraction of the walk, length in messages)
KINDS = ("nan", "inf", "huge", "saturate", "zero_accel", "repeat", "burst", "back", "future",
         "past", "jump_back", "jump_forward", "gap", "zero_stamp", "negative_stamp", "frame",
         "interleave")
_fault = st.tuples(st.sampled_from(KINDS), st.floats(0.0, 1.0), st.integers(1, 300))
#: whole-stream faults: a bogus first stamp, all-zero stamps, one message, all saturated
_whole = st.sampled_from([None, None, None, "first_1ns", "first_hour_early", "all_zero_stamps",
                          "one_message", "all_saturated", "all_nan"])


class Stream:
    """A message sequence: stamps (int ns), gyro, accel, frame ids; ``clean`` rows before
    ``first_fault`` are the walk's own."""

    def __init__(self, faults, whole=None):
        stamps = BASE_NS + np.rint(WALK.t_s * 1e9).astype(np.int64)
        rows = [[int(s), list(g), list(a), "imu_link"] for s, g, a in
                zip(stamps, WALK.gyro_rad_s.tolist(), WALK.accel_m_s2.tolist(), strict=True)]
        first = len(rows)
        for kind, where, length in sorted(faults, key=lambda f: -f[1]):
            k = min(int(where * (len(rows) - 1)), len(rows) - 1)
            if kind == "gap" and k + 1 >= len(rows):
                continue
            first = min(first, k + 1 if kind == "gap" else k)
            _inject(rows, kind, k, length)
        if whole is not None:
            first = 0
            _whole_fault(rows, whole)
        self.first_fault = first
        self.stamps = np.array([r[0] for r in rows], dtype=np.int64)
        self.gyro = np.array([r[1] for r in rows], dtype=float).reshape(-1, 3)
        self.accel = np.array([r[2] for r in rows], dtype=float).reshape(-1, 3)
        self.frames = np.array([r[3] for r in rows], dtype=object)

    def __len__(self):
        return self.stamps.size


def _inject(rows, kind, k, length):
    end = min(k + length, len(rows))
    if kind in ("nan", "inf", "huge", "saturate", "zero_accel"):
        for r in rows[k:end]:
            if kind == "nan":
                r[1] = [math.nan, r[1][1], r[1][2]]
            elif kind == "inf":
                r[2] = [r[2][0], -math.inf, r[2][2]]
            elif kind == "huge":
                r[1] = [r[1][0], 1e6, r[1][2]]
            elif kind == "saturate":
                r[1] = [40.0, r[1][1], r[1][2]]
            else:
                r[2] = [0.0, 0.0, 0.0]
    elif kind == "repeat":  # a stale driver: the same message again and again
        rows[k + 1:k + 1] = [list(rows[k]) for _ in range(min(length, 50))]
    elif kind == "burst":  # many messages on one stamp, different values
        rows[k + 1:k + 1] = [[rows[k][0], list(rows[j][1]), list(rows[j][2]), rows[k][3]]
                             for j in range(k, min(k + 20, len(rows)))]
    elif kind == "back":
        rows[k][0] -= 5_000_000
    elif kind == "future":
        rows[k][0] += 1000 * 10**9
    elif kind == "past":
        rows[k][0] -= 3600 * 10**9
    elif kind in ("jump_back", "jump_forward"):
        shift = (-100 if kind == "jump_back" else 100) * 10**9
        for r in rows[k:]:
            r[0] += shift
    elif kind == "gap":  # no input for up to 3 s
        del rows[k + 1:min(k + 1 + length, len(rows) - 1)]
    elif kind == "zero_stamp":
        for r in rows[k:min(k + 3, end + 1)]:
            r[0] = 0
    elif kind == "negative_stamp":
        rows[k][0] = -5 * 10**9
    elif kind == "frame":
        for r in rows[k:min(k + 5, end + 1)]:
            r[3] = "other_imu"
    elif kind == "interleave":  # a second sensor, same frame, its clock 10 ms ahead
        out = []
        for r in rows[k:end]:
            out += [r, [r[0] + 10_000_000, list(r[1]), list(r[2]), r[3]]]
        rows[k:end] = out


def _whole_fault(rows, whole):
    if whole == "first_1ns":
        rows[0][0] = 1
    elif whole == "first_hour_early":
        rows[0][0] -= 3600 * 10**9
    elif whole == "all_zero_stamps":
        for r in rows:
            r[0] = 0
    elif whole == "one_message":
        del rows[1:]
    elif whole == "all_saturated":
        for r in rows:
            r[1] = [40.0, -40.0, 40.0]
    elif whole == "all_nan":
        for r in rows:
            r[2] = [math.nan] * 3


# -- shared checks ----------------------------------------------------------------------------


def assert_state_sound(ekf):
    """Finite state; P symmetric and positive semi-definite."""
    p = ekf.cov
    assert np.isfinite(p).all() and np.isfinite(ekf.pos).all() and np.isfinite(ekf.vel).all()
    assert all(math.isfinite(c) for c in ekf.q)
    scale = max(1.0, float(np.abs(p).max()))
    assert np.abs(p - p.T).max() <= 1e-9 * scale
    assert np.linalg.eigvalsh(0.5 * (p + p.T)).min() >= -1e-9 * scale


def assert_gate_adds_up(gate, n_messages):
    assert gate.accepted >= 0 and all(v >= 0 for v in gate.rejections.values())
    assert gate.accepted + sum(gate.rejections.values()) == n_messages


_prefix_cache = {}


def clean_prefix(n):
    """`Navigator.run` on the first ``n`` rows of the clean walk (given rate), one chunk."""
    if n not in _prefix_cache:
        nav = Navigator(CFG, rate_hz=RATE_HZ)
        stamps = np.rint(WALK.t_s[:n] * 1e9).astype(np.int64)
        t = (stamps - stamps[0]) / 1e9  # the gate's time base
        _prefix_cache.clear()
        _prefix_cache[n] = nav.run(t, WALK.gyro_rad_s[:n], WALK.accel_m_s2[:n],
                                   keep_full_covariance=True)
    return _prefix_cache[n]


def navigate(stream, cuts, cfg=CFG, rate_hz=RATE_HZ):
    """The gate's header rules and `Navigator.run` in the chunks ``cuts``; returns the
    navigator and the per-row results (None after a refused first chunk)."""
    nav = Navigator(cfg, rate_hz=rate_hz)
    n = len(stream)
    edges = sorted({0, n, *[c for c in cuts if 0 < c < n]})
    parts = []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        before = (nav.gate.accepted, dict(nav.gate.rejections), nav.gate.epoch_ns)
        codes, t = nav.gate.check_headers(stream.stamps[a:b], stream.frames[a:b])
        try:
            parts.append(nav.run(t, stream.gyro[a:b], stream.accel[a:b], header_codes=codes))
        except RateUnknownError:
            assert rate_hz is None and not parts
            # Refused before any sample was consumed (the header counts aside).
            assert nav.gate.accepted == before[0] == 0
            for reason in ("non_finite", "time_not_increasing", "time_outlier",
                           "beyond_hard_limit", "rate_unknown"):
                assert nav.gate.rejections[reason] == before[1][reason]
            return nav, None
    return nav, parts


def _joined(parts, name):
    return np.concatenate([getattr(p, name) for p in parts])


# -- the Navigator ----------------------------------------------------------------------------

CASES = {
    # issue 11 item 1: a bogus early first stamp
    "first_1ns": ([], "first_1ns"), "first_hour_early": ([], "first_hour_early"),
    # 2: one future (or past) stamp mid-walk; a real jump back (restarted driver, looped bag)
    "future": ([("future", 0.5, 1)], None), "past": ([("past", 0.6, 1)], None),
    "jump_back": ([("jump_back", 0.5, 1)], None),
    "jump_forward": ([("jump_forward", 0.5, 1)], None),
    # 4: all-zero accelerometer (with detectors are / mv: see the Navigator test)
    "zero_accel": ([("zero_accel", 0.0, 300)], None),
    # 5: one message, all-zero stamps
    "one_message": ([], "one_message"), "all_zero_stamps": ([], "all_zero_stamps"),
    # 11: a gap of 3 s; 12: two publishers interleaving; 15: frame_id change, zero stamps,
    # all saturated, all rejected
    "gap": ([("gap", 0.4, 300)], None), "interleave": ([("interleave", 0.3, 300)], None),
    "frame_and_zero": ([("frame", 0.3, 5), ("zero_stamp", 0.5, 3)], None),
    "all_saturated": ([], "all_saturated"), "all_nan": ([], "all_nan"),
    # the soak's faults: NaN, stale, future, duplicate, burst, gap
    "soak": ([("nan", 0.2, 3), ("repeat", 0.3, 20), ("future", 0.4, 1), ("burst", 0.5, 1),
              ("back", 0.6, 1), ("gap", 0.7, 150), ("huge", 0.8, 2), ("inf", 0.9, 1)], None),
}


def _examples(names=tuple(CASES)):
    def add(test):
        for name in names:
            faults, whole = CASES[name]
            test = example(faults=faults, whole=whole)(test)
        return test
    return add


@settings(max_examples=5, deadline=None, derandomize=True, database=None, phases=FAST,
          suppress_health_check=[HealthCheck.too_slow])
@_examples()
@given(faults=st.lists(_fault, max_size=5), whole=_whole)
def test_navigator_survives_every_sequence(faults, whole):
    stream = Stream(faults, whole)
    n = len(stream)
    # In chunks, with the rate given.
    nav, parts = navigate(stream, [n // 3, n // 3 + 1, 2 * n // 3])
    assert_gate_adds_up(nav.gate, n)
    assert_state_sound(nav.ekf)
    position = _joined(parts, "position")
    assert position.shape == (n, 3) and np.isfinite(position).all()
    k = stream.first_fault
    if k > 0:
        ref = clean_prefix(k)
        np.testing.assert_allclose(position[:k], ref.position, atol=1e-9)
        np.testing.assert_allclose(_joined(parts, "position_covariance")[:k],
                                   ref.position_covariance, atol=1e-12)
    # One chunk, the rate inferred from the stamps: the same gate decisions, or refused.
    inferred, parts = navigate(stream, [], rate_hz=None)
    assert_state_sound(inferred.ekf)
    if parts is not None:
        assert inferred.gate.rejections == nav.gate.rejections
        assert inferred.time_jumps == nav.time_jumps
    # Sample by sample (`feed` after the header rules): the same decisions and counters.
    one = Navigator(CFG, rate_hz=RATE_HZ)
    gate = one.gate
    for i in range(n):
        s_ = int(stream.stamps[i])
        if gate.check_header(s_ // 10**9, s_ % 10**9, stream.frames[i]) is None:
            one.feed(gate.time_s(s_), stream.gyro[i], stream.accel[i])
    assert gate.rejections == nav.gate.rejections and gate.accepted == nav.gate.accepted
    assert gate.time_jumps == nav.time_jumps and one.jump_resets == nav.jump_resets
    np.testing.assert_allclose(one.ekf.pos, nav.ekf.pos, atol=1e-9)
    assert_state_sound(one.ekf)


@pytest.mark.parametrize("detector", ["are", "mv", "shoe", "footfall"])
def test_an_all_zero_accelerometer_is_refused_for_alignment_with_every_detector(detector):
    """Issue 11 item 4: no ZeroDivisionError; the rest is refused (gravity implausible) while
    the accelerometer reads zero, and the walk aligns with gravity once it returns."""
    cfg = CFG.replace(**{"detector.type": detector})
    stream = Stream([("zero_accel", 0.0, 300)])
    nav, parts = navigate(stream, [100, 101], cfg=cfg)
    aligned = _joined(parts, "aligned")
    assert not aligned[:300].any() and aligned[-1]
    assert 9.0 < nav.gravity_m_s2 < 10.6
    assert_state_sound(nav.ekf)


# -- replay of generated bags -----------------------------------------------------------------


def _replay(stream, tmp_path, name):
    bag = tmp_path / name
    bagio.write_imu_messages(bag, stream.stamps, stream.gyro, stream.accel,
                             frame_ids=stream.frames, topic="/imu")
    out = tmp_path / f"{name}_out"
    out.mkdir()
    return replay.replay_bag(bag, out, CFG, write_report=False, exact_predictor=False,
                             keep_arrays=True, chunk_samples=500)


_replay_count = {"n": 0}


REPLAY_CASES = ("first_1ns", "future", "jump_back", "one_message", "all_zero_stamps",
                "frame_and_zero", "all_saturated", "interleave", "soak")


@settings(max_examples=2, deadline=None, derandomize=True, database=None, phases=FAST,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@_examples(REPLAY_CASES)
@given(faults=st.lists(_fault, max_size=4), whole=_whole)
def test_replay_of_generated_bags_succeeds_with_the_same_counts_or_refuses_in_one_line(
        tmp_path, faults, whole):
    stream = Stream(faults, whole)
    _replay_count["n"] += 1
    name = f"bag{_replay_count['n']}"
    ref, parts = navigate(stream, list(range(500, len(stream), 500)), rate_hz=None)
    try:
        res = _replay(stream, tmp_path, name)
    except bagio.BagError as err:
        text = str(err)
        assert "\n" not in text and text
        assert (parts is None or ref.gate.accepted == 0
                or ref.gate.saturated == ref.gate.accepted), text
        return
    assert parts is not None and ref.gate.accepted > 0
    s = res.summary
    assert s["samples"] == len(stream)
    assert s["rejections"] == ref.gate.rejections
    assert s["time_jumps"] == ref.time_jumps and s["time_jump_resets"] == ref.jump_resets
    assert sum(s["rejections"].values()) + int(res.arrays["accepted"].sum()) == len(stream)
    assert np.isfinite(res.arrays["position"]).all()
    assert all(v is None or math.isfinite(v) for v in s["final_position_m"])
    assert (res.out_dir / "trajectory.csv").read_text().count("\n") == len(stream) + 1
    # Accepted time lines are parts of the walk's (the interleaved sensor is 10 ms ahead).
    assert 0 <= s["duration_s"] <= WALK.t_s[-1] - WALK.t_s[0] + 0.011
    k = stream.first_fault
    if k > 0:
        # The replay infers the rate from the stamps, as the Navigator reference does.
        np.testing.assert_allclose(res.arrays["position"][:k],
                                   _joined(parts, "position")[:k], atol=1e-9)


# -- the node (real rclpy) --------------------------------------------------------------------


class NodeHarness:
    """A ZuptNode and a feeder on one executor; messages published over DDS."""

    def __init__(self, context):
        params = [Parameter("input.nominal_rate_hz", value=RATE_HZ),
                  Parameter("node.diagnostics_period_s", value=60.0)]
        self.node = ZuptNode(context=context, parameter_overrides=params)
        self.feeder = rclpy.create_node("zupt_adversarial_feeder", context=context)
        self.pub = self.feeder.create_publisher(Imu, "imu", 10)
        self.poses = []
        self.feeder.create_subscription(PoseWithCovarianceStamped, "/zupt_node/pose",
                                        self.poses.append, 100000)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.feeder)
        self.sent = 0
        self.spin_until(lambda: self.pub.get_subscription_count() >= 1
                        and self.node._pose_pub.get_subscription_count() >= 1, "discovery")

    def spin_until(self, predicate, what, timeout_s=30.0):
        import time
        end = time.monotonic() + timeout_s
        while not predicate():
            if time.monotonic() > end:
                pytest.fail(f"timed out waiting for {what}", pytrace=False)
            self.executor.spin_once(timeout_sec=0.02)

    def publish(self, stream, burst=50):
        for k in range(len(stream)):
            m = Imu()
            s = int(stream.stamps[k])
            m.header.stamp.sec, m.header.stamp.nanosec = s // 10**9, s % 10**9
            m.header.frame_id = str(stream.frames[k])
            g, a = stream.gyro[k], stream.accel[k]
            m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = map(float, g)
            m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z = map(
                float, a)
            self.pub.publish(m)
            self.sent += 1
            if self.sent % burst == 0 or k == len(stream) - 1:
                self.spin_until(lambda: self.node.messages_received >= self.sent,
                                f"the node to receive {self.sent} messages")
        for _ in range(20):  # let the last outputs arrive
            self.executor.spin_once(timeout_sec=0.01)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.feeder.destroy_node()


@pytest.fixture(scope="module")
def node_harness(context):
    h = NodeHarness(context)
    yield h
    h.close()


NODE_CASES = ("first_1ns", "future", "jump_back", "interleave", "frame_and_zero",
              "all_zero_stamps", "soak")


@settings(max_examples=2, deadline=None, derandomize=True, database=None, phases=FAST,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(faults=st.lists(_fault, max_size=3), whole=st.none())
def _generated_node_case(node_harness, faults, whole):
    _check_node(node_harness, Stream(faults, whole))


_node_runs = {"n": 0}


def _check_node(h, stream):
    node = h.node
    # Stamps of a time range of their own (outputs of the previous run still in flight never
    # match this run's), zero and negative ones kept.
    _node_runs["n"] += 1
    stream.stamps = np.where(stream.stamps > 0, stream.stamps + _node_runs["n"] * 10**12,
                             stream.stamps)
    for _ in range(20):
        h.executor.spin_once(timeout_sec=0.01)
    node.reset()
    h.poses.clear()
    received, accepted = node.messages_received, node.samples_accepted
    rejected = sum(node.rejection_counts().values())
    pending, errors = node.pending_samples, node.internal_errors
    h.sent = node.messages_received
    h.publish(stream)
    assert node.internal_errors == errors
    assert node.messages_received - received == len(stream)
    assert (node.samples_accepted - accepted) + (node.pending_samples - pending) + (
        sum(node.rejection_counts().values()) - rejected) == len(stream)
    for p in h.poses:
        pos, o = p.pose.pose.position, p.pose.pose.orientation
        assert all(math.isfinite(c) for c in (pos.x, pos.y, pos.z, o.x, o.y, o.z, o.w))
        assert all(math.isfinite(c) for c in p.pose.covariance)
    if node.navigator is not None:
        assert_state_sound(node.navigator.ekf)
    node.diagnostic_status()  # computes without error
    node.publish_diagnostics()
    k = stream.first_fault
    if k > 0 and node.epoch_ns is not None:
        # The reference in the node's time base (its epoch is its first valid stamp ever).
        t = (stream.stamps[:k] - node.epoch_ns) / 1e9
        ref = Navigator(CFG, rate_hz=RATE_HZ).run(t, stream.gyro[:k], stream.accel[:k])
        index = {int(s): i for i, s in enumerate(stream.stamps[:k].tolist())}
        before = [p for p in h.poses if stamp_to_ns(p.header.stamp) in index]
        for p in before:
            i = index[stamp_to_ns(p.header.stamp)]
            pos = p.pose.pose.position
            np.testing.assert_allclose([pos.x, pos.y, pos.z],
                                       frames.ned_to_enu_vector(ref.position[i]), atol=1e-9)


@pytest.mark.parametrize("case", NODE_CASES)
def test_the_node_survives_the_issue_cases(node_harness, case):
    faults, whole = CASES[case]
    _check_node(node_harness, Stream(faults, whole))


def test_the_node_survives_generated_sequences(node_harness):
    _generated_node_case(node_harness)


def test_the_generated_sequences_are_large_enough():
    """The sizes this file relies on: a walk of ~900 messages per sequence, so the Navigator's
    5 generated and 15 explicit sequences alone exceed 10,000 messages."""
    assert N_WALK >= 800 and len(CASES) == 15
    assert 20 * N_WALK > 10_000
    assert ns_to_stamp(BASE_NS).sec == 1_700_000_000
