"""Specification of zupt_ros.core.input_gate: the one set of input rules.

- header rules: a stamp <= 0 ns or with nanosec >= 1e9 is ``invalid_stamp``; a frame id other
  than the stream's (the first valid message's) is ``frame_id_changed``; the first valid stamp
  is the epoch, times are (stamp - epoch) ns / 1e9;
- sample rules: NaN/inf -> ``non_finite``; a time not after the last accepted one ->
  ``time_not_increasing``; an axis beyond the hard limit -> ``beyond_hard_limit``; an axis at or
  beyond the full scale is accepted and counted as clipped on that axis;
- a gyro ceiling is learnt without the range: one flat top (a stretch of >= 20 ms within 0.5 %,
  above 200 deg/s, entered from below, not exceeded later in its excursion) makes its level the
  ceiling (at the end of its excursion, `input_gate.CEILING_TOPS`), samples at it are clipped
  from then on, a rate 5 % beyond it refutes it; one full scale for the three
  axes and both signs: the largest rate of any axis so far 5 % beyond a learnt level refutes
  that level, before it flags a sample (a walk's rounded 286 deg/s tops after 430 deg/s
  swings are no ceiling), and within ``imu.gyro_clip_shared_band`` below the lowest learnt
  level every axis is clipped on a flat step (within the tolerance of the sample before); on a
  real
  run (Koroglu 53) the ceiling is found near 502 deg/s on y; six real walks (smooth peaks up to
  600-700 deg/s, steady-rate plateaus) get no gyro clip flag;
- every rejected sample is counted once under its reason; accepted + rejected = offered;
- the batch path (`check_headers`, `check_batch`) gives the decisions, counters and clip flags
  of the sample-by-sample path (`check_header`, `check`), in any chunking;
- `estimate_rate_hz`: 1 / median positive step, unmoved by gaps, outlier stamps, repeats;
- `short_step_fraction`: the share of steps below half a period: 0 for a sensor's own stamps,
  even jittered by +-20 % of the period or floored to 1 ms, (n - 1) / n for packets of n
  stamped on arrival (the gate's, over its accepted times alike); the diagnostics warn above
  `STAMP_BUNCHING_WARN`;
- `restart` forgets the stream (time order, frame id), not the counters;
- time line: a stamp more than max(1 s, 100 periods) from the last accepted one is a
  ``time_outlier``, rejected alone; `JUMP_CONFIRM_SAMPLES` consecutive ones that follow each
  other are a time jump: the last is accepted, ``time_jumps`` counts it, `jump` says which way
  (a backward jump is refused, still counted, with ``reset_on_time_jump`` false), the samples
  before it move from ``time_outlier`` to ``time_jump_start`` (in any chunking);
- a jump that leaves a time line of fewer than `JUMP_CONFIRM_SAMPLES` accepted samples (a bogus
  first stamp) moves the epoch to the confirming sample's stamp (``rebased``, ``rebase_rows``,
  ``rebased_t``);
- interleaving: a block of accepted samples with many out-of-order stamps, or at 1.5 x the
  reference rate, sets `interleaving` (a reason) and counts an entry.
"""

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from zupt_ros.core.config import ConfigError, NavConfig
from zupt_ros.core.input_gate import (
    CLIP_KEYS,
    INTERLEAVE_BLOCK,
    JUMP_CONFIRM_SAMPLES,
    REJECTION_REASONS,
    STAMP_BUNCHING_WARN,
    InputGate,
    estimate_rate_hz,
    plausible_rate_hz,
    reason_of,
    short_step_fraction,
)

IMU = NavConfig().imu  # full scale 34.9 rad/s, 156.9 m/s^2; hard limits 69.8 rad/s, 490.3 m/s^2
REST = ((0.0, 0.0, 0.0), (0.0, 0.0, -9.81))


def test_defaults_put_the_hard_limits_beyond_the_full_scale():
    assert IMU.gyro_hard_limit_rad_s == pytest.approx(2 * math.radians(2000.0), rel=1e-3)
    assert IMU.accel_hard_limit_m_s2 == pytest.approx(50 * 9.80665, rel=1e-3)
    with pytest.raises(ConfigError, match="gyro_hard_limit_rad_s"):
        NavConfig().replace(**{"imu.gyro_hard_limit_rad_s": 30.0})
    with pytest.raises(ConfigError, match="accel_hard_limit_m_s2"):
        NavConfig().replace(**{"imu.accel_hard_limit_m_s2": 100.0})


def test_header_rules_and_time_base():
    gate = InputGate(IMU)
    assert gate.check_header(0, 0, "imu") == "invalid_stamp"
    assert gate.check_header(-1, 5, "imu") == "invalid_stamp"
    assert gate.check_header(3, 1_000_000_000, "imu") == "invalid_stamp"
    assert gate.check_header(1_700_000_000, 5, "imu") is None  # the epoch and the frame
    assert gate.epoch_ns == 1_700_000_000 * 10**9 + 5
    assert gate.check_header(1_700_000_000, 7, "other") == "frame_id_changed"
    assert gate.check_header(1_700_000_001, 5, "imu") is None
    assert gate.time_s(1_700_000_001 * 10**9 + 5) == 1.0
    assert gate.time_s(gate.epoch_ns + 1) == 1e-9  # ns resolution on epoch stamps
    assert gate.rejections["invalid_stamp"] == 3 and gate.rejections["frame_id_changed"] == 1


def test_sample_rules_reject_count_and_keep_the_clock():
    gate = InputGate(IMU)
    assert gate.check(1.0, *REST) is None
    assert gate.check(1.0, *REST) == "time_not_increasing"
    assert gate.check(0.5, *REST) == "time_not_increasing"
    assert gate.check(1.1, (math.nan, 0.0, 0.0), REST[1]) == "non_finite"
    assert gate.check(math.inf, *REST) == "non_finite"
    assert gate.check(1.2, (0.0, 0.0, -70.0), REST[1]) == "beyond_hard_limit"
    assert gate.check(1.3, REST[0], (0.0, 500.0, 0.0)) == "beyond_hard_limit"
    assert gate.t_last_s == 1.0  # rejected samples do not advance the clock
    assert gate.check(1.2, *REST) is None
    assert gate.accepted == 2 and gate.rejected == 6
    assert gate.rejections == {"invalid_stamp": 0, "frame_id_changed": 0, "non_finite": 2,
                               "time_not_increasing": 2, "time_outlier": 0, "time_jump_start": 0,
                               "beyond_hard_limit": 2, "rate_unknown": 0}


def test_full_scale_is_accepted_and_flagged_per_axis():
    gate = InputGate(IMU)
    full_g, full_a = IMU.gyro_range_rad_s, IMU.accel_range_m_s2
    assert gate.check(1.0, (full_g, 0.0, -full_g - 1.0), (0.0, 0.0, -9.81)) is None
    assert gate.last_clip_gyro == (True, False, True)
    assert gate.check(1.01, (0.0, full_g * 0.999, 0.0), (-full_a, 0.0, 0.0)) is None
    assert gate.last_clip_gyro is None  # accel clipping is counted, not handed to the EKF
    assert gate.clipped == {"clipped_gyro_x": 1, "clipped_gyro_y": 0, "clipped_gyro_z": 1,
                            "clipped_accel_x": 1, "clipped_accel_y": 0, "clipped_accel_z": 0}
    assert gate.rejected == 0


def test_restart_forgets_the_stream_not_the_counters():
    gate = InputGate(IMU)
    assert gate.check_header(5, 0, "a") is None and gate.check(5.0, *REST) is None
    assert gate.check(4.0, *REST) == "time_not_increasing"
    gate.restart()
    assert gate.check_header(1, 0, "b") is None  # a new sensor after ~/reset
    assert gate.check(4.0, *REST) is None
    assert gate.rejections["time_not_increasing"] == 1 and gate.epoch_ns == 5 * 10**9


def test_discarded_samples_move_to_their_reason():
    gate = InputGate(IMU)
    for k in range(5):
        assert gate.check(k * 1e-6, *REST) is None
    gate.discard_accepted("rate_unknown", 5)
    assert gate.accepted == 0 and gate.rejections["rate_unknown"] == 5
    assert gate.check(0.0, *REST) is None  # the time order restarted


def test_rate_estimate_is_robust_to_gaps_outliers_and_repeats():
    t = np.arange(400) / 400.0
    assert estimate_rate_hz(t) == pytest.approx(400.0, rel=1e-9)
    bad = t.copy()
    bad[0] = -3600.0  # a first stamp an hour early
    bad[100] = 1000.0  # one future stamp
    assert estimate_rate_hz(bad) == pytest.approx(400.0, rel=1e-9)
    gappy = np.concatenate([t, t + 10.0])
    assert estimate_rate_hz(gappy) == pytest.approx(400.0, rel=1e-9)
    repeats = np.repeat(t, 2)  # every stamp twice: half the steps are zero
    assert estimate_rate_hz(repeats) == pytest.approx(400.0, rel=1e-9)
    assert math.isnan(estimate_rate_hz([1.0])) and math.isnan(estimate_rate_hz([2.0, 2.0]))
    assert plausible_rate_hz(400.0) and not plausible_rate_hz(1e6)
    assert not plausible_rate_hz(math.nan)
    gate = InputGate(IMU)
    for tk in repeats:
        gate.check(float(tk), *REST)
    assert gate.rate_hz == pytest.approx(400.0, rel=1e-9)


def _arrival_stamps(t, packet):
    """Stamps of samples ``t`` delivered in packets of ``packet``, each stamped on arrival: the
    packet's last sample time, + 1 us per message."""
    last = np.minimum(np.arange(t.size) // packet * packet + packet - 1, t.size - 1)
    return t[last] + 1e-6 * (np.arange(t.size) % packet)


def test_stamps_taken_on_delivery_in_packets_are_told_from_a_sensor_s_own_jittered_ones():
    rng = np.random.default_rng(7)
    for rate in (60.0, 100.0, 400.0, 820.0):
        t = 1.0 + np.arange(4000) / rate
        assert short_step_fraction(t) == 0.0
        jittered = t + rng.uniform(-0.2, 0.2, t.size) / rate
        assert short_step_fraction(jittered) == 0.0
        assert short_step_fraction(np.unique(np.floor(t * 1e3) / 1e3)) < 0.01  # ms clock
        assert short_step_fraction(t + rng.uniform(-0.5, 0.5, t.size) / rate) == \
            pytest.approx(0.125, abs=0.02)  # +-half-period jitter: 1/8 of the steps
        for packet in (2, 4, 8):
            assert short_step_fraction(_arrival_stamps(t, packet), rate) == pytest.approx(
                (packet - 1) / packet, abs=1e-3)
        assert short_step_fraction(_arrival_stamps(t, 2)) > STAMP_BUNCHING_WARN
    assert math.isnan(short_step_fraction([1.0]))
    gate = InputGate(IMU)
    assert math.isnan(gate.short_step_fraction)
    t = 1.0 + np.arange(3000) / 400.0
    gate.check_batch(t[:1500], np.zeros((1500, 3)), np.tile(REST[1], (1500, 1)))
    assert gate.short_step_fraction == 0.0
    late = _arrival_stamps(t, 4)[1500:]
    for tk in late:  # the per-sample path keeps the same window
        gate.check(float(tk), *REST)
    assert gate.short_step_fraction == pytest.approx(0.75, abs=1e-2)


def _feed(gate, times):
    return [gate.check(float(tk), *REST) for tk in times]


def test_an_outlier_stamp_either_way_is_rejected_alone():
    gate = InputGate(IMU)
    t = np.arange(2000) / 400.0
    future, past = t.copy(), t.copy()
    future[800] += 1000.0
    past[1200] -= 3600.0
    for times in (future, past):
        gate = InputGate(IMU)
        reasons = _feed(gate, times)
        bad = [k for k, r in enumerate(reasons) if r is not None]
        assert bad == [800] or bad == [1200]
        assert gate.rejections["time_outlier"] == 1 and gate.time_jumps == 0
        assert gate.accepted == len(t) - 1 and gate.jump is None


def test_a_time_jump_is_confirmed_by_consecutive_samples_and_starts_a_new_time_line():
    """Either way the samples before the confirming one were held, and are accepted with it
    (`InputGate.replayed`, in time order, before it): they start the new time line, nothing is
    lost. In batches (`check_batch`) alike: the rows of the confirming call are accepted, those
    held in an earlier call (returned as outliers there) are in `replayed`."""
    t = np.arange(1000) / 400.0
    held = JUMP_CONFIRM_SAMPLES - 1
    for shift, direction in ((-3600.0, "back"), (+50.0, "forward"), (-1.5, "back")):
        times = np.concatenate([t, t[-1] + shift + t[1:]])
        gate = InputGate(IMU)
        k = 1000 + JUMP_CONFIRM_SAMPLES - 1  # the sample that confirms the jump
        reasons = _feed(gate, times[:k])
        assert reasons[1000:] == ["time_outlier"] * held
        assert gate.check(float(times[k]), *REST) is None
        assert gate.jump == direction and gate.time_jumps == 1
        assert gate.t_last_s == times[k]
        assert [r[0] for r in gate.replayed] == times[k - held:k].tolist()
        assert all(r is None for r in _feed(gate, times[k + 1:]))
        assert gate.jump is None and gate.time_jumps == 1 and gate.replayed == []
        # The samples that led to the confirmation are no outliers: they are accepted.
        assert gate.rejections["time_outlier"] == 0 and gate.rejected == 0
        assert gate.accepted == times.size
        assert gate.rate_hz == pytest.approx(400.0)
        # The batch path, the run cut anywhere, even between its samples: the same counters.
        for cut in (1000, 1003, k, k + 1):
            batch = InputGate(IMU)
            codes = []
            for a, b in ((0, cut), (cut, len(times))):
                n = b - a
                ok, c, _ = batch.check_batch(times[a:b], np.tile(REST[0], (n, 1)),
                                             np.tile(REST[1], (n, 1)))
                codes += [reason_of(int(x)) for x in c]
            assert batch.rejections == gate.rejections and batch.accepted == gate.accepted
            assert batch.time_jumps == 1 and batch.t_last_s == gate.t_last_s
            first = max(cut, 1000) if cut <= k else 1000  # rows of the confirming call
            assert codes[1000:first] == ["time_outlier"] * (first - 1000)  # returned at once
            assert codes[first:] == [None] * (len(times) - first)
            assert batch.jump_rows == ([] if cut > k else [(first - cut, direction)])
            earlier = times[1000:first] if cut <= k else []
            assert [r[0] for r in batch.replayed] == list(earlier)


def test_a_small_step_back_is_not_a_jump_and_a_broken_run_is_not_either():
    t = np.arange(1000) / 400.0
    gate = InputGate(IMU)
    _feed(gate, t)
    assert set(_feed(gate, t[-1] - 0.5 + t[1:200])) == {"time_not_increasing"}
    assert gate.time_jumps == 0
    # Future stamps that alternate with the real stream: never 10 in a row, never a jump.
    gate = InputGate(IMU)
    times = np.arange(4000) / 400.0
    times[1001:1100:2] += 1000.0
    reasons = _feed(gate, times)
    assert gate.time_jumps == 0 and reasons.count("time_outlier") == 50
    assert gate.rejections["time_jump_start"] == 0


def test_a_backward_jump_is_refused_but_counted_without_reset_on_time_jump():
    t = np.arange(1000) / 400.0
    gate = InputGate(IMU, reset_on_time_jump=False)
    _feed(gate, t)
    reasons = _feed(gate, t[:500])
    assert set(reasons) == {"time_outlier"} and gate.time_jumps == 1
    assert gate.rejections["time_outlier"] == 500 and gate.rejections["time_jump_start"] == 0
    assert gate.t_last_s == t[-1]
    forward = _feed(gate, t[-1] + 20.0 + t[:20])  # forward: a gap, taken whatever the flag
    assert forward[JUMP_CONFIRM_SAMPLES - 1] is None and gate.jump is None
    assert gate.time_jumps == 2


@pytest.mark.parametrize("first_ns", [1, 1_700_000_000 * 10**9 - 3600 * 10**9])
def test_a_bogus_first_stamp_is_left_behind_and_the_epoch_moves_to_the_real_time_line(
        first_ns):
    """One message stamped 1 ns (or an hour early), then 400 Hz epoch stamps: the jump to
    the real time line, confirmed by its 10th sample, moves the epoch to the real line's first
    stamp (its time 0, the next ones counted from it; the 9 held before the confirming one are
    accepted with it, `replayed`): only the bogus sample is lost, sample by sample and in any
    chunking."""
    base = 1_700_000_000 * 10**9
    stamps = np.concatenate([[first_ns], base + np.arange(2000, dtype=np.int64) * 2_500_000])
    k = JUMP_CONFIRM_SAMPLES  # the row that confirms the jump (the real line's 10th sample)
    one = InputGate(IMU)
    times = []
    for i, s_ in enumerate(stamps.tolist()):
        assert one.check_header(s_ // 10**9, s_ % 10**9, "imu") is None
        r = one.check(one.time_s(s_), *REST)
        assert r == (None if i == 0 or i >= k else "time_outlier")  # until confirmed
        assert one.rebased == (i == k)
        times += [x[0] for x in one.replayed] + ([one.t_last_s] if r is None and i else [])
    assert one.epoch_ns == stamps[1] and one.time_jumps == 1
    assert one.rejected == 0 and one.accepted == len(stamps)
    assert times == ((stamps[1:] - stamps[1]) / 1e9).tolist()
    assert one.t_first_s == 0.0 and one.rate_hz == pytest.approx(400.0)
    for cut in (1, 5, k, k + 1, 700):
        batch = InputGate(IMU)
        got = []
        for a, b in ((0, cut), (cut, len(stamps))):
            codes, t = batch.check_headers(stamps[a:b], np.full(b - a, "imu", dtype=object))
            ok, codes, _ = batch.check_batch(t, np.tile(REST[0], (b - a, 1)),
                                             np.tile(REST[1], (b - a, 1)), codes)
            start = cut if 1 < cut <= k else 1  # the new line's first row in the confirming call
            assert batch.rebase_rows == ([start - a] if a <= start < b else [])
            rebased = t if batch.rebased_t is None else batch.rebased_t
            got += [x[0] for x in batch.replayed] + rebased[ok].tolist()
        assert batch.epoch_ns == one.epoch_ns and batch.rejections == one.rejections
        assert got[1:] == times and batch.t_last_s == one.t_last_s
        assert batch.accepted == one.accepted
    # A jump after a long time line does not move the epoch.
    long_line = InputGate(IMU)
    for s_ in np.concatenate([stamps[1:], stamps[1:] + 100 * 10**9]).tolist():
        long_line.check_header(s_ // 10**9, s_ % 10**9, "imu")
        long_line.check(long_line.time_s(s_), *REST)
        assert not long_line.rebased
    assert long_line.epoch_ns == base and long_line.time_jumps == 1


def test_a_bogus_future_first_stamp_does_not_lock_the_stream_out_without_reset():
    """With ``reset_on_time_jump`` false a jump back from a real time line is refused; a jump
    back from one bogus first sample (a stamp an hour ahead) is not: the real line is taken
    from its first sample, the epoch moves to it."""
    base = 1_700_000_000 * 10**9
    stamps = np.concatenate([[base + 3600 * 10**9],
                             base + np.arange(500, dtype=np.int64) * 2_500_000])
    gate = InputGate(IMU, reset_on_time_jump=False)
    reasons = []
    for s_ in stamps.tolist():
        gate.check_header(s_ // 10**9, s_ % 10**9, "imu")
        reasons.append(gate.check(gate.time_s(s_), *REST))
    assert reasons[JUMP_CONFIRM_SAMPLES:] == [None] * (500 - JUMP_CONFIRM_SAMPLES + 1)
    assert gate.time_jumps == 1 and gate.epoch_ns == stamps[1]
    assert gate.rejected == 0 and gate.accepted == len(stamps)


def test_the_jump_threshold_is_one_second_or_a_hundred_periods():
    gate = InputGate(IMU)
    assert gate.jump_threshold_s() == 1.0
    _feed(gate, np.arange(50) / 20.0)  # 20 Hz: 5 s
    assert gate.jump_threshold_s() == pytest.approx(5.0)
    assert gate.check(2.45 + 4.0, *REST) is None  # 4 s late: a gap, not an outlier
    assert gate.check(6.45 + 5.5, *REST) == "time_outlier"


def test_interleaved_publishers_are_detected():
    rng = np.random.default_rng(3)
    t = np.arange(4000) / 400.0
    # Two sensors on one topic, the second's clock 10 ms ahead: arrival order alternates.
    times = np.empty(8000)
    times[0::2], times[1::2] = t, t + 1e-2 + rng.normal(0, 1e-4, t.size)
    gate = InputGate(IMU)
    _feed(gate, times)
    assert gate.interleaving is not None and "interleave" in gate.interleaving
    assert gate.interleaving_detections == 1
    # Same clock, accepted at twice the rate the navigator works at.
    gate = InputGate(IMU)
    gate.reference_rate_hz = 400.0
    _feed(gate, np.sort(np.concatenate([t, t + 1.2e-3])))
    assert gate.interleaving is not None and "Hz" in gate.interleaving
    # One sensor with jitter and the odd repeated stamp: never.
    gate = InputGate(IMU)
    gate.reference_rate_hz = 400.0
    jittered = t + rng.normal(0, 2e-4, t.size)
    jittered[::97] = jittered[::97 ] - 5e-3
    _feed(gate, np.repeat(jittered, 1))
    assert gate.interleaving is None and gate.interleaving_detections == 0
    assert gate.accepted > 3 * INTERLEAVE_BLOCK


_value = st.one_of(st.floats(-100.0, 100.0), st.sampled_from([math.nan, math.inf, 34.9, -34.9,
                                                             69.8, 70.0, 156.9, 490.3, 491.0]))
_row = st.tuples(
    # stamp step (ns x 1e6), 0 = repeat; beyond +-1000 a time outlier or a jump
    st.one_of(st.integers(-2, 40), st.just(0), st.sampled_from([-5000, 3000, 1_000_000])),
    st.sampled_from(["ok", "ok", "ok", "zero", "frame"]),
    st.lists(_value, min_size=6, max_size=6))


def _build(rows):
    stamps, frames, values = [], [], []
    ns = 10**9
    for step, kind, vals in rows:
        ns += step * 1_000_000
        stamps.append(0 if kind == "zero" else max(ns, 1))
        frames.append("other" if kind == "frame" else "imu")
        values.append(vals)
    v = np.array(values, dtype=float).reshape(-1, 6)
    return np.array(stamps, dtype=np.int64), np.array(frames, dtype=object), v[:, :3], v[:, 3:]


_REST_VALUES = [0.0, 0.0, 0.0, 0.0, 0.0, 9.8]
# a forward jump of 3 s after 12 samples, confirmed by the 10th after it; cut among those
_FORWARD_JUMP = ([(2, "ok", _REST_VALUES)] * 12 + [(3000, "ok", _REST_VALUES)]
                 + [(2, "ok", _REST_VALUES)] * 12)
# a backward jump of 2 s after 12 samples; one from a line of 3 samples (the epoch moves)
_BACK_JUMP = ([(3000, "ok", _REST_VALUES)] + [(2, "ok", _REST_VALUES)] * 11
              + [(-2000, "ok", _REST_VALUES)] + [(2, "ok", _REST_VALUES)] * 12)
_SHORT_BACK_JUMP = _BACK_JUMP[:1] + _BACK_JUMP[10:]
# a bogus first stamp, 1000 s before the real line
_BOGUS_FIRST = [(2, "ok", _REST_VALUES), (1_000_000, "ok", _REST_VALUES)] + _BACK_JUMP[1:15]


@settings(max_examples=300, deadline=None, derandomize=True, database=None)
@given(rows=st.lists(_row, min_size=1, max_size=60), cuts=st.lists(st.integers(0, 60),
                                                                 max_size=4))
@example(rows=_FORWARD_JUMP, cuts=[])
@example(rows=_FORWARD_JUMP, cuts=[15])
@example(rows=_FORWARD_JUMP, cuts=[13, 21])
@example(rows=_BACK_JUMP, cuts=[15])
@example(rows=_SHORT_BACK_JUMP, cuts=[4, 8])
@example(rows=_BOGUS_FIRST, cuts=[])
@example(rows=_BOGUS_FIRST, cuts=[5])
def test_batch_decisions_equal_the_sample_by_sample_ones(rows, cuts):
    """Random streams (repeats, steps back, zero stamps, foreign frames, NaN/inf, values at
    and beyond full scale and hard limits), in random chunks: the same reason per message, the
    same counters and clip flags; every message counted once. (A message returned as a
    ``time_outlier`` before a later one confirmed its time jump is accepted then, in
    `replayed`; a batch relabels only its own rows.)"""
    stamps, frames, gyro, accel = _build(rows)

    def accept_replayed(gate, reasons, clips, times):
        # the messages returned as outliers that a confirmed jump accepted later (by stamp:
        # their times are in the new base if the epoch moved)
        for _, ns_k, _, _, clip_k in gate.replayed:
            k = max(i for i, r in enumerate(reasons) if r == "time_outlier" and stamps[i] == ns_k)
            reasons[k], clips[k] = None, clip_k

    one = InputGate(IMU)
    reasons, clips, times = [], [], []
    for k in range(len(stamps)):
        s = int(stamps[k])
        r = one.check_header(s // 10**9, s % 10**9, frames[k])
        times.append(one.time_s(s) if r is None else None)
        if r is None:
            r = one.check(times[-1], tuple(gyro[k]), tuple(accel[k]))
            clips.append(one.last_clip_gyro if r is None else None)
        else:
            clips.append(None)
        reasons.append(r)
        accept_replayed(one, reasons, clips, times)
    batch = InputGate(IMU)
    got, got_clips, got_t = [], [], []
    edges = sorted({0, len(stamps), *[c for c in cuts if c < len(stamps)]})
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        codes, t = batch.check_headers(stamps[a:b], frames[a:b])
        ok, codes, clip = batch.check_batch(t, gyro[a:b], accel[a:b], codes)
        got += [reason_of(int(c)) for c in codes]
        got_clips += [tuple(bool(x) for x in row) if row.any() else None for row in clip]
        got_t += t.tolist()
        accept_replayed(batch, got, got_clips, got_t)
        assert np.array_equal(ok, codes == 0)
    def same(r):
        return "time_outlier" if r == "time_jump_start" else r
    assert [same(r) for r in got] == [same(r) for r in reasons] and got_clips == clips
    assert batch.rejections == one.rejections and batch.clipped == one.clipped
    assert batch.accepted == one.accepted
    assert batch.accepted + sum(batch.rejections.values()) == len(stamps)
    assert set(batch.rejections) == set(REJECTION_REASONS)
    assert set(batch.clipped) == set(CLIP_KEYS)
    assert batch.t_last_s == one.t_last_s and batch.epoch_ns == one.epoch_ns
    assert batch.time_jumps == one.time_jumps and batch.saturated == one.saturated


# -- saturation found without the range (GyroCeiling) ------------------------------------------
def _gate_on(preset, path, **kw):
    from zupt_ros.io import datasets

    rec = datasets.load_preset(preset, path, **kw)
    gate = InputGate(NavConfig().imu)
    ok, _, clip = gate.check_batch(rec.t_s, rec.gyro_rad_s, rec.accel_m_s2)
    return rec, gate, ok, clip


def test_a_running_recording_s_flat_tops_teach_the_ceiling_and_are_flagged(data_dir):
    """Koroglu run 53 (3DM-GX5, pitch gyro flat-topping near 500 deg/s; default range 2000):
    the ceiling is learnt on y; only samples near it are flagged (on y within
    ``imu.gyro_clip_band`` below its own ceiling, on x and z within the shared band below it);
    streaming agrees."""
    rec, gate, ok, clip = _gate_on("koroglu_running", data_dir / "koroglu-running"
                                   / "SensorConnectData_53_GDLBIO.mat")
    assert clip[:, 1].sum() > 100
    level = [c for c in gate.ceilings[1].ceiling if c is not None]
    assert level and all(abs(math.degrees(c) - 502.0) < 5.0 for c in level)
    floor_y = min(level) * (1.0 - NavConfig().imu.gyro_clip_band) - 1e-12
    assert (np.abs(rec.gyro_rad_s[clip[:, 1], 1]) >= floor_y).all()
    floor = min(level) * (1.0 - NavConfig().imu.gyro_clip_shared_band) - 1e-12
    assert (np.abs(rec.gyro_rad_s[clip[:, 0], 0]) >= floor).all()
    assert (np.abs(rec.gyro_rad_s[clip[:, 2], 2]) >= floor).all()
    assert gate.clipped["clipped_gyro_y"] == int(clip[:, 1].sum())
    one = InputGate(NavConfig().imu)
    flags = []
    for k in range(len(rec.t_s)):
        assert one.check(rec.t_s[k], rec.gyro_rad_s[k], rec.accel_m_s2[k]) is None
        flags.append(one.last_clip_gyro or (False, False, False))
    assert np.array_equal(np.array(flags), clip) and one.clipped == gate.clipped


@pytest.mark.parametrize(("preset", "path", "kw"), [
    ("koroglu", "koroglu-gcp/own/SensorConnectData_31.csv", {}),
    ("xio", "xio-gait-tracking/short_walk.csv", {}),
    ("xio", "xio-gait-tracking/long_walk.csv", {}),
    ("openshoe", "openshoe-820hz/OpenShoeDataSet.txt", {}),
    ("umn", "umn-dual-foot-mocap/imuMeasLeft.csv", {}),
    ("gaitmap", "gaitmap/imu_sample.csv", {"foot": "left"}),
])
def test_walks_have_no_false_clip_flags(data_dir, preset, path, kw):
    """Smooth swing peaks (up to 600-700 deg/s) and steady-rate plateaus are not a ceiling."""
    _, gate, _, clip = _gate_on(preset, data_dir / path, **kw)
    assert clip.sum() == 0
    assert gate.clipped["clipped_gyro_x"] == gate.clipped["clipped_gyro_y"] == (
        gate.clipped["clipped_gyro_z"]) == 0


def test_one_flat_top_is_the_ceiling_once_its_excursion_ends_and_a_faster_rate_refutes_it():
    from zupt_ros.core.input_gate import GyroCeiling

    c = GyroCeiling(math.radians(200.0), 0.005, 0.02)
    t, last = [0.0], [0.0]

    def top(level, n=8):  # a ramp into a flat top of n samples at 200 Hz, then down to 0
        out = []
        for v in [0.5 * level, 0.8 * level] + [level] * n + [0.5 * level, 0.0]:
            prev = abs(last[0])
            out.append(c.update(v, prev if prev >= c.min_rad_s else 0.0, t[0]))
            last[0] = v
            t[0] += 0.005
        return out

    assert c.ceiling == [None, None]
    assert not any(top(9.0))  # the first flat top: the ceiling, once that excursion ends
    assert c.ceiling[0] == pytest.approx(9.0, rel=0.005)
    assert not any(top(6.0))  # a lower flat top: below the ceiling's band, not clipped
    assert c.ceiling[0] == pytest.approx(9.0, rel=0.005)
    assert sum(top(9.0 * 1.002)) == 8  # from now on a sample at the ceiling is clipped
    # 20 % above: refuted at its first sample (none flagged), its own flat top the new level
    assert not any(top(9.0 * 1.2)) and c.ceiling[0] == pytest.approx(10.8, rel=0.005)


def _feed_rates(c, values, t0=0.0, step_s=0.005, jitter_s=0.0):
    """Feed |rates| (rad/s) to a `GyroCeiling` at 200 Hz (steps alternately shortened and
    lengthened by ``jitter_s``); returns the flags and the next time."""
    out, prev, t = [], 0.0, t0
    for k, v in enumerate(values):
        out.append(c.update(v, prev if prev >= c.min_rad_s else 0.0, t))
        prev = abs(v)
        t += step_s + (jitter_s if k % 2 else -jitter_s)
    return out, t


def test_at_100_hz_a_flat_top_needs_four_samples_a_noisy_smooth_apex_is_none():
    """20 ms is two sample steps at 100 Hz: a smooth apex (a simulated swing's 422 / 427 / 422
    deg/s) with noise that brings its three top samples within the tolerance, stride after
    stride, teaches no ceiling (`FLAT_MIN_SAMPLES`); a real flat top of four samples at one
    level, twice, does."""
    from zupt_ros.core.input_gate import FLAT_MIN_SAMPLES, GyroCeiling

    assert FLAT_MIN_SAMPLES == 4
    apex = np.radians([300.0, 386.7, 408.7, 424.4, 425.0, 424.6, 408.7, 386.7, 300.0, 100.0])
    c = GyroCeiling(math.radians(200.0), 0.005, 0.02)
    t = 0.0
    for _ in range(20):
        flags, t = _feed_rates(c, apex, t0=t + 1.0, step_s=0.01)
        assert not any(flags)
    assert c.ceiling == [None, None] and c.levels == ([], [])
    top = np.radians([300.0, 408.7, 497.0, 497.2, 496.9, 497.1, 408.7, 300.0, 100.0])
    for _ in range(2):
        _, t = _feed_rates(c, top, t0=t + 1.0, step_s=0.01)
    assert math.degrees(c.ceiling[0]) == pytest.approx(497.05, abs=0.2)


def test_a_flat_top_that_wanders_is_found_on_its_flattest_20_ms_with_jittered_stamps():
    """The Koroglu run 66 pitch top at sample 1171 (deg/s): its first sample is 0.6 % below the
    rest, so the stretch from it never stays within 0.5 %; the flattest stretch after it does.
    Its stamps jitter by +-10 us per 5 ms step: 4 steps may measure 19.99 ms."""
    from zupt_ros.core.input_gate import GyroCeiling

    c = GyroCeiling(math.radians(200.0), 0.005, 0.02)
    top = np.radians([300.0, 415.6, 447.0, 477.4, 494.6, 496.9, 496.9, 496.9, 497.2, 497.7,
                      495.0, 485.5, 470.6, 447.8, 300.0, 100.0])
    flags, t = _feed_rates(c, top, jitter_s=-1e-5)
    assert math.degrees(c.ceiling[0]) == pytest.approx(497.3, abs=0.5)  # one flat top
    assert not any(flags)  # learnt at the end of the excursion, flagged from then on
    flags, _ = _feed_rates(c, top, t0=t + 0.2)
    assert flags == [bool(v >= c.ceiling[0] * 0.995) for v in top] and sum(flags) == 6


def test_a_learnt_ceiling_flags_the_whole_flat_top_of_a_compensated_output():
    """The Koroglu run 30 pitch top at 33.67 s (deg/s, 200 Hz): the compensated output of the
    clipped channel drifts over 498-508 and enters through 498.3 and 503.6 after a rise of
    50 deg/s per sample, so those samples are clipped too. Once two such tops taught the
    ceiling (~507.5), a gate with ``imu.gyro_clip_band`` 3 % flags every sample of the top
    from 498.3 to 505.6, and no sample of the ramps; the axis's other sign has no ceiling and
    flags nothing. At the default band (the 0.5 % tolerance) the first two are missed."""
    import dataclasses

    top = [300.0, 378.7, 429.1, 478.9, 498.3, 503.6, 505.3, 505.8, 506.1, 506.3, 506.6, 507.0,
           507.5, 507.7, 507.9, 507.8, 507.5, 507.1, 506.7, 506.4, 506.2, 506.2, 506.5, 506.9,
           507.2, 507.3, 505.6, 483.5, 459.9, 437.4, 300.0, 100.0]
    for band, lowest in ((0.03, 498.0), (NavConfig().imu.gyro_clip_band, 505.0)):
        flags = _flags_of_tops(InputGate(dataclasses.replace(NavConfig().imu,
                                                             gyro_clip_band=band)), top)
        assert flags == [lowest < v < 510.0 for v in top]


def _flags_of_tops(gate, top):
    """Feed three positive copies of the y rates ``top`` (deg/s, 200 Hz), then one negative;
    check the ceiling learnt on y+ and no flag on y-; the y flags of the third top."""
    t, third = 0.0, None
    for sign, rounds in ((1.0, 3), (-1.0, 1)):
        for _ in range(rounds):
            flags = []
            for v in top + [0.0] * 20:
                assert gate.check(t, np.radians((0.0, sign * v, 0.0)), (0.0, 0.0, 9.81)) is None
                flags.append(bool(gate.last_clip_gyro and gate.last_clip_gyro[1]))
                t += 0.005
        if sign > 0:
            assert gate.ceilings[1].ceiling[0] == pytest.approx(math.radians(507.5), rel=0.003)
            third = flags[:len(top)]
        else:
            assert not any(flags)
    return third


def test_a_steady_rate_below_the_peak_of_its_swing_is_not_a_flat_top():
    """A foot turning at a steady 300 deg/s for 40 ms and then faster (walks' plateaus): the
    flat stretch is not the top of its excursion, however often it repeats."""
    from zupt_ros.core.input_gate import GyroCeiling

    c = GyroCeiling(math.radians(200.0), 0.005, 0.02)
    swing = np.radians([250.0, 300.0] + [300.5] * 8 + [330.0, 380.0, 420.0, 380.0, 250.0, 50.0])
    t = 0.0
    for _ in range(5):
        flags, t = _feed_rates(c, swing, t0=t + 0.1)
        assert not any(flags)
    assert c.ceiling == [None, None] and c.levels == ([], [])
    _feed_rates(c, swing[:10], t0=t + 0.1)  # the same plateau ending its excursion:
    _feed_rates(c, np.radians([100.0]), t0=t + 0.3)  # a top: the ceiling
    assert math.degrees(c.ceiling[0]) == pytest.approx(300.5, abs=0.5)


def test_one_full_scale_a_ceiling_learnt_on_one_axis_clips_flat_steps_of_every_axis():
    """One range register per device: after y's flat tops, a sample of x, z (or y's other
    sign) is clipped when it lies within ``imu.gyro_clip_shared_band`` below the lowest learnt
    level AND within ``imu.gyro_clip_tolerance`` of the sample before it (a flat step: a
    clipped top is flat, a smooth peak passing the level is not); so the first sample of a
    top is not flagged, the second is; a rate on any axis 5 % above a learnt level refutes it;
    band 0 turns this off."""
    import dataclasses

    def gate_with(band):
        return InputGate(dataclasses.replace(NavConfig().imu, gyro_clip_shared_band=band))

    top = [300.0, 450.0] + [500.0] * 6 + [450.0, 300.0, 100.0]
    rows = [(0.0, v, 0.0) for v in top] * 2  # two y flat tops: 500 deg/s is the ceiling
    low = (0.0, 0.0, 100.0)
    probe = [(-495.0, 0.0, 0.0), (-494.0, 0.0, 0.0), low,  # an x top of two samples
             (0.0, 0.0, 492.0), (0.0, 0.0, 492.5), low,  # z
             (0.0, -491.0, 0.0), (0.0, -491.0, 0.0), low,  # y's other sign
             (489.0, 0.0, 0.0), (489.0, 0.0, 0.0), low,  # flat, but below the level
             (450.0, 0.0, 0.0), (496.0, 0.0, 0.0), (470.0, 0.0, 0.0), low,  # a smooth peak
             (0.0, 0.0, 480.0), (0.0, 0.0, 493.0), (0.0, 0.0, 495.0), low]  # steep, then flat
    for band, expected in ((0.02, [None, (True, False, False), None,
                                   None, (False, False, True), None,
                                   None, (False, True, False), None,
                                   None, None, None,
                                   None, None, None, None,
                                   None, None, (False, False, True), None]),
                           (0.0, [None] * 20)):
        gate = gate_with(band)
        t = 0.0
        for r in rows:
            assert gate.check(t, np.radians(r), (0.0, 0.0, 9.81)) is None
            t += 0.005
        assert gate.ceilings[1].ceiling[0] == pytest.approx(math.radians(500.0))
        got = []
        for r in probe:
            assert gate.check(t, np.radians(r), (0.0, 0.0, 9.81)) is None
            got.append(gate.last_clip_gyro)
            t += 0.005
        assert got == expected
        if band:
            assert gate.shared_clip_level_rad_s() == pytest.approx(math.radians(490.0))
            gate.check(t, np.radians((0.0, 0.0, 530.0)), (0.0, 0.0, 9.81))  # z at 1.06 x
            assert gate.ceilings[1].ceiling[0] is None  # no common full scale at 500
            assert gate.shared_clip_level_rad_s() == math.inf


def _feed_gate(gate, rows_deg_s, t0=0.0):
    """Feed gyro rows (deg/s) at 200 Hz through `InputGate.check`; their flags, the next time."""
    flags, t = [], t0
    for r in rows_deg_s:
        assert gate.check(t, np.radians(r), (0.0, 0.0, 9.81)) is None
        flags.append(gate.last_clip_gyro)
        t += 0.005
    return flags, t


def _walk_stride(swing_deg_s=430.0, axis=1):
    """One stride of a walk like Koroglu 32 (deg/s): a smooth swing peak of ``swing_deg_s`` on
    ``axis`` (+), then a rounded y- top at 286 deg/s, five samples within 0.5 % (its swing's
    top: a flat top by the 20 ms rule, twice at one level), then rest."""
    swing = [(0.0, 0.0, 0.0)] * 3
    for v in (0.6, 0.8, 1.0, 0.8, 0.6, 0.25):
        row = [0.0, 0.0, 0.0]
        row[axis] = v * swing_deg_s
        swing.append(tuple(row))
    top = [-250.0, -270.0, -283.0, -285.0, -286.0, -286.0, -286.0, -285.0, -280.0, -260.0,
           -150.0, 0.0]
    return swing + [(0.0, v, 0.0) for v in top] + [(0.0, 0.0, 0.0)] * 5


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_one_full_scale_a_level_below_a_faster_rate_seen_on_any_axis_is_no_ceiling(axis):
    """Koroglu 32 (a walk) had y- 'ceilings' at 286-318 deg/s, learnt from rounded tops while
    its swings had reached 430-460 deg/s: a gyro has one full scale for its axes and both
    signs, so a level that any axis has exceeded by 5 % is not it. Strides with 430 deg/s
    swings (on y+, or x, or z) and y- tops at 286 deg/s: no ceiling, no flag, stride after
    stride; the same tops with swings of 290 deg/s (below 1.05 x 286) teach the ceiling and
    are flagged from the second on (the rule is what removes them)."""
    gate = InputGate(NavConfig().imu)
    t = 0.0
    for _ in range(10):
        flags, t = _feed_gate(gate, _walk_stride(430.0, axis), t)
        assert flags == [None] * len(flags)
    assert all(c.ceiling == [None, None] for c in gate.ceilings)
    assert gate.gyro_peak_rad_s == pytest.approx(math.radians(430.0))
    gate, t, flagged = InputGate(NavConfig().imu), 0.0, []
    for _ in range(4):
        flags, t = _feed_gate(gate, _walk_stride(290.0, axis), t)
        flagged.append(sum(bool(f and f[1]) for f in flags))
    assert flagged[0] == 0 and flagged[1] == flagged[2] == flagged[3] == 5
    assert gate.ceilings[1].ceiling[1] == pytest.approx(math.radians(285.8), rel=0.005)


def test_one_full_scale_a_learnt_ceiling_is_refuted_by_any_axis_or_sign_5_percent_beyond():
    """A ceiling learnt at 500 deg/s on y+ (two flat tops) stands while every axis stays within
    5 % of it (a compensated output's axes clip at levels 3 % apart and overshoot by up to
    2 %: 520 deg/s on x leaves it), and goes at the first sample of any axis or sign beyond
    525 deg/s (z+, y- or x-), before that sample or any later one is flagged by it; the
    same level is not learnt again."""
    top = [(0.0, v, 0.0) for v in (300.0, 450.0) + (500.0,) * 6 + (450.0, 300.0, 100.0)]
    for beyond in ((0.0, 0.0, 530.0), (0.0, -530.0, 0.0), (-530.0, 0.0, 0.0)):
        gate = InputGate(NavConfig().imu)
        _, t = _feed_gate(gate, top * 2)
        assert gate.ceilings[1].ceiling[0] == pytest.approx(math.radians(500.0))
        flags, t = _feed_gate(gate, [(520.0, 0.0, 0.0), (100.0, 0.0, 0.0)] + top, t)
        assert gate.ceilings[1].ceiling[0] is not None and sum(bool(f) for f in flags) == 6
        flags, t = _feed_gate(gate, [(0.0, 500.0, 0.0), beyond, (0.0, 500.0, 0.0)] + top, t)
        assert flags[0] == (False, True, False) and flags[1:] == [None] * (len(flags) - 1)
        assert gate.ceilings[1].ceiling == [None, None]
        flags, _ = _feed_gate(gate, top * 3, t)  # never again: 500 is below 530 / 1.05
        assert flags == [None] * len(flags) and gate.ceilings[1].ceiling == [None, None]


def test_one_full_scale_flags_the_x_flat_tops_of_a_real_run_and_no_walk_sample(data_dir):
    """Koroglu run 53 clips x- at about 494 deg/s in tops of 1-3 samples (too short to teach
    x its own ceiling), 1.5 % below y's learnt level: with the reasoned shared band (3 %), its
    x samples there that are flat with the sample before are flagged (the second sample of
    each top), every flagged x / z sample is such a flat step, and batch and streaming agree;
    Koroglu walk 31 and x-io (peaks up to 630 deg/s, no flat tops) get no flag on any axis."""
    band = 0.03
    import dataclasses

    from zupt_ros.io import datasets

    imu = dataclasses.replace(NavConfig().imu, gyro_clip_shared_band=band)
    rec = datasets.load_preset("koroglu_running", data_dir / "koroglu-running"
                               / "SensorConnectData_53_GDLBIO.mat")
    gate = InputGate(imu)
    _, _, clip = gate.check_batch(rec.t_s, rec.gyro_rad_s, rec.accel_m_s2)
    g = np.abs(rec.gyro_rad_s)
    assert clip[:, 0].sum() >= 5 and (np.degrees(g[:, 0]) >= 490.0).sum() < 20
    step = np.abs(np.diff(g, axis=0, prepend=0.0))
    for axis in (0, 2):
        rows = np.flatnonzero(clip[:, axis])
        assert (step[rows, axis] <= imu.gyro_clip_tolerance * g[rows, axis]).all()
        assert (np.degrees(g[rows, axis]) > 480.0).all()
    one = InputGate(imu)
    flags = []
    for k in range(len(rec.t_s)):
        assert one.check(rec.t_s[k], rec.gyro_rad_s[k], rec.accel_m_s2[k]) is None
        flags.append(one.last_clip_gyro or (False, False, False))
    assert np.array_equal(np.array(flags), clip) and one.clipped == gate.clipped
    for preset, path in (("koroglu", "koroglu-gcp/own/SensorConnectData_31.csv"),
                         ("xio", "xio-gait-tracking/short_walk.csv")):
        walk = datasets.load_preset(preset, data_dir / path)
        flags = InputGate(imu).check_batch(walk.t_s, walk.gyro_rad_s, walk.accel_m_s2)[2]
        assert not flags.any(), path


def test_simulated_clipped_runs_teach_the_ceiling_and_every_later_clipped_sample_is_flagged():
    """Simulated jog / run at 200 and 400 Hz, the gyro clipping at 500 deg/s (default range
    2000): only samples at the level or within ``imu.gyro_clip_band`` below it are flagged
    and, per sign from its first flag on (the excursion after its second flat top), every one
    at the level; the same motion unclipped flags nothing."""
    from zupt_ros.core.sim import simulate_walk

    level = math.radians(500.0)
    for gait, seed, rate_hz in (("jog", 1, 200.0), ("run", 2, 200.0), ("run", 3, 400.0)):
        kw = dict(rate_hz=rate_hz, gait=gait, seed=seed, mounting_rpy_rad=(0.05, -0.1, 0.0))
        clipped = simulate_walk(30, gyro_range_rad_s=level, **kw)
        g = clipped.gyro_rad_s
        at = np.abs(g) >= level * (1.0 - 1e-9)
        near = np.abs(g) >= level * (1.0 - NavConfig().imu.gyro_clip_band)
        clip = InputGate(NavConfig().imu).check_batch(clipped.t_s, g, clipped.accel_m_s2)[2]
        assert not (clip & ~near).any() and at.sum() > 500
        for sign in (1.0, -1.0):
            at_s = at[:, 1] & (g[:, 1] * sign > 0)
            if not at_s.any():
                continue  # (a jog clips one sign only)
            first = np.flatnonzero(clip[:, 1] & at_s)[0]
            assert clip[first:, 1][at_s[first:]].all() and at_s[first:].sum() > 0.8 * at_s.sum()
        truth = simulate_walk(30, **kw)
        assert not InputGate(NavConfig().imu).check_batch(
            truth.t_s, truth.gyro_rad_s, truth.accel_m_s2)[2].any()
