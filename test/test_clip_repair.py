"""clip_repair: clipped gyro peaks rebuilt causally, with a bounded latency.

Specification:
- `fit_parabola` recovers a parabola exactly and refuses fewer than 3 points;
- a clipped simulated peak is rebuilt from 3 unclipped samples either side: the excess rotation
  over 424-ish simulated clipped swings is recovered within 25 % (median within 15 %), every
  rebuilt sample is at least its reading, and the peak is never below the clip level;
- samples are held from the first clipped one until 3 unclipped samples follow the clip on every
  clipped axis, and released in order, unclipped ones unchanged; a clip held longer than
  ``max_hold_s`` is released as read, with a bounded rotation noise;
- each rebuilt clip of duration T carries one rotation noise (S T)^2 about its body axis, on its
  last sample (S = ``filter.clip_fit_rate_sigma_deg_s``, calibrated on real peaks by
  `bench/clip_repair_calibration.py`); on the simulated clipped swings that noise covers the
  rebuild's error (|error| <= 3 sigma on >= 95 % of the clips);
- the touchdown fit (a ``solver`` and ``touchdown_max_s`` > 0): a swing's rebuilt samples wait
  until its footfall's stance has lasted ``stance_window_s`` (or ended), then come out in
  order, none lost; each clip's excess rotation is the amount that makes the solver's
  velocities smallest, within 0 <= A <= W T, with the parabola's profile and never below the
  reading; a solver that gives None, or no footfall within ``touchdown_max_s``, releases the
  parabola's rebuild unchanged, counted unfitted;
- each fitted excess carries its posterior sigma (`_fitted_covariance`: s / |J| for one run
  seen by the touchdown, s^2 the stated velocity variance plus the residual; the uniform prior
  (W T)^2 / 12 where the touchdown does not see it); on simulated clipped jog / run swings the
  sigma covers the fitted excess's error (|error| <= 3 sigma on >= 95 % of the clips) without
  being the prior; the fitted clip's last sample carries it and the position variance it
  leaves;
- `Navigator` fits with its own strapdown (`ekf.ZuptEkf.strapdown_velocities`), which
  integrates exactly as the filter's propagation does; while a swing waits for its fit, the
  navigator's output follows that strapdown through the waiting rows, and a clipped simulated
  gait's error over all rows is then no worse than without the fit.
"""

import copy
import math
import pickle

import numpy as np
import pytest

from zupt_ros.core.clip_repair import (
    MAX_UNKNOWN_ANGLE_RAD,
    NEIGHBOURS,
    PeakRepair,
    _fitted_covariance,
    fit_parabola,
)
from zupt_ros.core.config import NavConfig
from zupt_ros.core.input_gate import InputGate
from zupt_ros.core.pipeline import Navigator
from zupt_ros.core.sim import ImuNoise, simulate_walk

NOISE = ImuNoise(math.radians(0.5) / 60.0, 0.2e-3 * 9.80665)


def test_fit_parabola_is_exact_on_a_parabola_and_needs_three_points():
    tau = [-0.03, -0.025, -0.02, 0.02, 0.025, 0.03]
    a, b, c = fit_parabola(tau, [9.0 + 4.0 * x - 3000.0 * x * x for x in tau])
    assert (a, b, c) == pytest.approx((9.0, 4.0, -3000.0), rel=1e-9)
    assert fit_parabola([0.0, 1.0], [1.0, 2.0]) is None


def _repair_stream(walk, gate, repair):
    out = []
    for k in range(len(walk.t_s)):
        assert gate.check(walk.t_s[k], walk.gyro_rad_s[k], walk.accel_m_s2[k]) is None
        out += repair.add(walk.t_s[k], tuple(walk.gyro_rad_s[k]), k, None, None,
                          gate.last_clip_gyro)
    return out


def _clipped_and_true(gait: str, clip_deg_s: float, seed: int):
    """A 30 s simulated gait at 200 Hz read by a gyro clipping at ``clip_deg_s``, and the same
    motion read by an unclipped one."""
    kw = dict(rate_hz=200.0, gait=gait, noise=NOISE, seed=seed,
              mounting_rpy_rad=(0.05, -0.1, 0.0))
    return simulate_walk(30, gyro_range_rad_s=math.radians(clip_deg_s), **kw), \
        simulate_walk(30, **kw)


def test_a_clipped_simulated_peak_is_rebuilt_within_its_stated_tolerance():
    errors = []
    for gait, clip_deg_s, seed in (("jog", 800.0, 1), ("run", 1000.0, 2), ("jog", 600.0, 3)):
        clipped, truth = _clipped_and_true(gait, clip_deg_s, seed)
        cfg = NavConfig()
        out = _repair_stream(clipped, InputGate(cfg.imu),
                             PeakRepair(0.2, cfg.filter.clip_excess_rate_rad_s,
                                        cfg.filter.clip_fit_rate_sigma_rad_s))
        assert [o[2] for o in out] == list(range(len(out)))  # in order, none lost or repeated
        n = len(out)
        rebuilt = np.array([o[1] for o in out])
        read = clipped.gyro_rad_s[:n]
        assert (np.abs(rebuilt) >= np.abs(read) - 1e-15).all()
        at_level = np.abs(read) >= math.radians(clip_deg_s) * 0.995
        for axis in range(3):
            edges = np.flatnonzero(np.diff(np.r_[0, at_level[:, axis].astype(int), 0]))
            for s, e in zip(edges[::2], edges[1::2], strict=True):
                true_excess = np.sum(np.abs(truth.gyro_rad_s[s:e, axis])
                                     - np.abs(read[s:e, axis])) / 200.0
                got = np.sum(np.abs(rebuilt[s:e, axis]) - np.abs(read[s:e, axis])) / 200.0
                if got > 0 and true_excess > math.radians(1.0):
                    errors.append(abs(got - true_excess) / true_excess)
    errors = np.array(errors)
    assert errors.size > 100
    assert np.median(errors) < 0.15 and np.percentile(errors, 95) < 0.25


def _peak_stream(n_flat):
    """A 200 Hz rate on the y axis: a ramp up 10 rad/s^2 per sample into a flat top at 8 rad/s
    for ``n_flat`` samples, then down (flags as a gate would give them)."""
    up = [2.0 + 0.5 * k for k in range(13)]  # 2 .. 8
    flat = [8.0] * n_flat
    down = [8.0 - 0.5 * k for k in range(1, 13)]
    g = up[:-1] + flat + down
    return [(0.005 * k, (0.0, v, 0.0), None, False, None,
             (False, True, False) if v >= 8.0 else None) for k, v in enumerate(g)]


def test_samples_are_held_until_three_unclipped_ones_follow_and_come_out_in_order():
    rep = PeakRepair(0.2, math.radians(500.0), math.radians(45.0))
    stream = _peak_stream(10)
    released_at = {}
    for k, sample in enumerate(stream):
        for out in rep.add(*sample):
            released_at[out[0]] = k
    first_clip = next(k for k, s in enumerate(stream) if s[5] is not None)
    last_clip = max(k for k, s in enumerate(stream) if s[5] is not None)
    assert len(released_at) == len(stream)
    for k, s in enumerate(stream):  # late by the hold: released with the NEIGHBOURS-th after
        expected = last_clip + NEIGHBOURS if first_clip <= k <= last_clip + NEIGHBOURS else k
        assert released_at[s[0]] == expected
    assert rep.rebuilt == 1 and rep.unresolved == 0


def test_a_rebuilt_clip_carries_one_rotation_noise_about_its_axis_on_its_last_sample():
    rep = PeakRepair(0.2, math.radians(500.0), math.radians(45.0))
    out = [o for s in _peak_stream(10) for o in rep.add(*s)]
    noisy = [k for k, o in enumerate(out) if o[5] is not None]
    assert len(noisy) == 1
    var = out[noisy[0]][5]
    assert var[0] == var[2] == 0.0
    excess = sum((o[1][1] - 8.0) * 0.005 for o in out if o[1][1] > 8.0)
    assert excess > 0.01  # the ramps continue above the flat top
    assert rep.last_excess_rad == pytest.approx(excess)
    assert var[1] == pytest.approx((math.radians(45.0) * 10 * 0.005) ** 2)  # 10 samples: 50 ms
    # and the mean square of its excess rotation were it unknown, uniform in [0, W]: (W T)^2 / 3
    assert var[3] == var[5] == 0.0
    assert var[4] == pytest.approx((math.radians(500.0) * 10 * 0.005) ** 2 / 3.0)
    assert max(o[1][1] for o in out) > 8.1  # the rebuilt peak rises above the clip level


def test_a_clip_longer_than_the_hold_is_released_as_read_with_bounded_noise():
    # 50 ms: the 30-sample top overflows it
    rep = PeakRepair(0.05, math.radians(500.0), math.radians(45.0))
    stream = _peak_stream(30)
    out = [o for s in stream for o in rep.add(*s)]
    assert [o[1] for o in out] == [s[1] for s in stream]
    assert rep.unresolved >= 1 and rep.rebuilt == 0
    noise = [o[5] for o in out if o[5] is not None]
    assert noise and max(v[1] for v in noise) <= MAX_UNKNOWN_ANGLE_RAD**2 + 1e-15
    # the mean square of the unknown excess, (W T)^2 / 3 per released part, is not capped
    assert all(v[4] >= v[1] for v in noise)
    assert max(v[4] for v in noise) > 2.0 * MAX_UNKNOWN_ANGLE_RAD**2


def test_the_rotation_noise_of_a_rebuilt_clip_covers_its_error_on_simulated_swings():
    cfg = NavConfig()
    z = []
    for gait, clip_deg_s, seed in (("jog", 800.0, 4), ("run", 1000.0, 5), ("run", 700.0, 6)):
        clipped, truth = _clipped_and_true(gait, clip_deg_s, seed)
        out = _repair_stream(clipped, InputGate(cfg.imu),
                             PeakRepair(0.2, cfg.filter.clip_excess_rate_rad_s,
                                        cfg.filter.clip_fit_rate_sigma_rad_s))
        n = len(out)
        rebuilt = np.array([o[1] for o in out])
        read = clipped.gyro_rad_s[:n]
        noise = {k: o[5] for k, o in enumerate(out) if o[5] is not None}
        at_level = np.abs(read) >= math.radians(clip_deg_s) * 0.995
        for axis in range(3):
            edges = np.flatnonzero(np.diff(np.r_[0, at_level[:, axis].astype(int), 0]))
            for s, e in zip(edges[::2], edges[1::2], strict=True):
                var = noise.get(e - 1)
                if var is None or var[axis] == 0.0:
                    continue  # not rebuilt (released as read)
                err = np.sum(np.abs(rebuilt[s:e, axis]) - np.abs(truth.gyro_rad_s[s:e, axis]))
                z.append(abs(err / 200.0) / math.sqrt(var[axis]))
    z = np.array(z)
    assert z.size > 100
    assert np.mean(z <= 3.0) >= 0.95


# The touchdown fit

W = math.radians(500.0)


def _swing_stream(n_flat, n_swing_after=20, n_stance=8):
    """`_peak_stream` followed by a swing of ``n_swing_after`` samples and a stance."""
    peak = _peak_stream(n_flat)
    t0 = peak[-1][0]
    tail = [(t0 + 0.005 * (k + 1), (0.0, 1.0, 0.0), None, k >= n_swing_after, None, None)
            for k in range(n_swing_after + n_stance)]
    return peak + tail


def _excess_solver(wanted_rad, calls):
    """A solver whose 'velocity' is the y rotation above 8 rad/s minus ``wanted_rad``, at each
    sample first..last (so the fit must add exactly ``wanted_rad`` to the clip)."""
    def solver(t, gyros, accels, first, last):
        calls.append((len(t), first, last))
        extra = sum(max(0.0, g[1] - 8.0) * 0.005 for g in gyros)
        return [extra - wanted_rad, 0.0, 0.0] * (last - first + 1)
    return solver


def _fitted_repair(solver, touchdown_max_s=0.8):
    rep = PeakRepair(0.2, W, math.radians(45.0), touchdown_max_s, 0.02)
    rep.solver = solver
    return rep


@pytest.mark.parametrize("wanted_deg", [1.0, 6.0])
def test_the_touchdown_fit_gives_the_clip_the_rotation_the_footfall_asks_for(wanted_deg):
    stream = _swing_stream(10)
    calls = []
    rep = _fitted_repair(_excess_solver(math.radians(wanted_deg), calls))
    released_at = {}
    out = []
    for k, sample in enumerate(stream):
        got = rep.add(*sample)
        for o in got:
            released_at[o[0]] = k
        out += got
    assert [o[0] for o in out] == [s[0] for s in stream]  # in order, none lost or repeated
    stance_k = next(k for k, s in enumerate(stream) if s[3])
    window_k = next(k for k, s in enumerate(stream) if s[3] and s[0] - stream[stance_k][0] >= 0.02)
    first_clip = next(k for k, s in enumerate(stream) if s[5] is not None)
    assert all(released_at[s[0]] == window_k for s in stream[first_clip:window_k + 1])
    # the fit asks for the stance window; its final Jacobian also from the first row (the
    # position at the footfall)
    window = (stance_k - first_clip, window_k - first_clip)
    assert calls and all(c[1:] in (window, (0, window[1])) for c in calls)
    assert {c[1:] for c in calls} == {window, (0, window[1])}
    extra = sum(max(0.0, o[1][1] - 8.0) * 0.005 for o in out)
    assert extra == pytest.approx(math.radians(wanted_deg), abs=1e-6)
    read = {s[0]: s[1] for s in stream}
    assert all(o[1][1] >= read[o[0]][1] for o in out)  # never below the reading
    assert all(o[1] == read[o[0]] for o in out if o[0] not in
               {s[0] for s in stream if s[5] is not None})  # only clipped samples change
    assert rep.touchdown_fits == 1 and rep.touchdown_unfitted == 0 and rep.idle


def test_the_touchdown_fit_stays_within_the_physical_bound():
    out = []
    rep = _fitted_repair(_excess_solver(math.radians(90.0), []))
    for sample in _swing_stream(10):
        out += rep.add(*sample)
    # 10 clipped samples of 5 ms: at most W T = 25 deg, and at most W on any sample; the
    # 90 deg asked for pushes the peak's middle to W
    extra = sum(max(0.0, o[1][1] - 8.0) * 0.005 for o in out)
    assert extra <= W * 0.05 + 1e-9
    assert max(o[1][1] for o in out) == pytest.approx(8.0 + W, abs=1e-9)
    assert rep.touchdown_fits == 1


def test_without_velocities_or_a_footfall_the_parabola_is_released_unfitted():
    plain = PeakRepair(0.2, W, math.radians(45.0))
    want = [o for s in _swing_stream(10) for o in plain.add(*s)]
    rep = _fitted_repair(lambda *a: None)
    assert [o for s in _swing_stream(10) for o in rep.add(*s)] == want
    assert rep.touchdown_fits == 0 and rep.touchdown_unfitted == 1
    # no stance within 0.1 s of the clip: released as the parabola rebuilt it, 0.1 s on
    rep = _fitted_repair(_excess_solver(0.1, []), touchdown_max_s=0.1)
    stream = _swing_stream(10, n_swing_after=60)
    plain = PeakRepair(0.2, W, math.radians(45.0))
    want = [o for s in stream for o in plain.add(*s)]
    out, released_at = [], {}
    for k, s in enumerate(stream):
        got = rep.add(*s)
        released_at.update({o[0]: k for o in got})
        out += got
    assert out == want[:len(out)] and len(out) == len(stream)
    assert rep.touchdown_fits == 0 and rep.touchdown_unfitted == 1
    assert stream[released_at[stream[12][0]]][0] - stream[12][0] <= 0.1 + 0.006


@pytest.mark.parametrize("good_calls", [1, 2, 3, 5])
def test_a_solver_that_stops_giving_velocities_midway_releases_the_parabola_unfitted(
        good_calls):
    """The solver's None (no velocities) may come on any call of the fit (its Gauss-Newton
    probes, the line search): the rows are released as the parabola rebuilt them, counted
    unfitted, never a traceback."""
    inner = _excess_solver(math.radians(3.0), [])
    calls = []

    def solver(*args):
        calls.append(1)
        return inner(*args) if len(calls) <= good_calls else None

    plain = PeakRepair(0.2, W, math.radians(45.0))
    want = [o for s in _swing_stream(10) for o in plain.add(*s)]
    rep = _fitted_repair(solver)
    assert [o for s in _swing_stream(10) for o in rep.add(*s)] == want
    assert len(calls) > good_calls  # the None did come during the fit
    assert rep.touchdown_fits == 0 and rep.touchdown_unfitted == 1 and rep.idle


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_velocities_are_no_velocities_for_the_fit(bad):
    """A solver giving NaN / inf velocities (a diverged state) gives the fit nothing to read:
    the parabola's rebuild is released unfitted, with no NaN among its noise terms."""
    plain = PeakRepair(0.2, W, math.radians(45.0))
    want = [o for s in _swing_stream(10) for o in plain.add(*s)]
    rep = _fitted_repair(lambda t, g, a, first, last: [bad, 0.0, 0.0] * (last - first + 1))
    out = [o for s in _swing_stream(10) for o in rep.add(*s)]
    assert out == want
    assert all(math.isfinite(x) for o in out if o[5] is not None for x in o[5])
    assert rep.touchdown_fits == 0 and rep.touchdown_unfitted == 1


def test_the_navigators_strapdown_integrates_as_the_filter_propagates():
    """`ZuptEkf.strapdown_velocities` from a copy of the state equals the velocities that
    `propagate` reaches on the same samples, and leaves the filter as it was."""
    import copy

    w = simulate_walk(6, rate_hz=200.0, gait="jog", noise=NOISE, seed=7)
    nav = Navigator(NavConfig())
    nav.run(w.t_s[:400], w.gyro_rad_s[:400], w.accel_m_s2[:400])
    ekf = nav.ekf
    before = copy.deepcopy(ekf)
    dts = np.diff(w.t_s[399:460]).tolist()
    gyros, accels = w.gyro_rad_s[400:460].tolist(), w.accel_m_s2[400:460].tolist()
    got = ekf.strapdown_velocities(dts, gyros, accels, 50, 59)
    state = ekf.strapdown_start()
    for dt, g, a in zip(dts, gyros, accels, strict=True):
        state = ekf.strapdown_step(state, dt, g, a)
    assert np.array_equal(ekf.cov, before.cov) and ekf.vel == before.vel and ekf.q == before.q
    want = []
    for k, (dt, g, a) in enumerate(zip(dts, gyros, accels, strict=True)):
        before.propagate(dt, g, a)
        if k >= 50:
            want.extend(before.vel)
    assert got == pytest.approx(want, abs=1e-12)
    q, _, _, v, p = state
    assert (q, v, p) == (pytest.approx(before.q, abs=1e-12), pytest.approx(before.vel, abs=1e-12),
                         pytest.approx(before.pos, abs=1e-12))


@pytest.mark.parametrize(("gait", "clip_deg_s", "seed"), [("jog", 800.0, 5), ("run", 1000.0, 6)])
def test_while_a_swing_waits_for_its_touchdown_fit_the_output_follows_the_strapdown(
        gait, clip_deg_s, seed):
    """The rows waiting for the fit (a swing long) report the strapdown through them (the
    parabola's rebuild, `pipeline` module docstring), not the state before the hold: they
    follow the foot (RMS error <= 0.1 m where the foot covers 2-3 m per swing), and the
    error over all rows is that of navigating without the fit (the last navigated state there
    gave 0.65-0.93 m against 0.09-0.11 m on these gaits, `bench/sim_touchdown_fit.py`)."""
    w = simulate_walk(12, rate_hz=200.0, gait=gait, noise=NOISE, seed=seed,
                      gyro_range_rad_s=math.radians(clip_deg_s),
                      mounting_rpy_rad=(0.05, -0.1, 0.0))
    cfg = NavConfig().replace(**{"imu.gyro_range_rad_s": math.radians(clip_deg_s) * 0.9999})
    nav = Navigator(cfg, rate_hz=200.0)
    pos, waiting, aligned = [], [], []
    for k in range(len(w.t_s)):
        st = nav.push(w.t_s[k], w.gyro_rad_s[k], w.accel_m_s2[k])
        pos.append(st.position_m)
        waiting.append(bool(nav.repair.waiting))
        aligned.append(st.aligned)
    assert nav.repair.touchdown_fits >= 10
    first = int(np.argmax(aligned))
    truth = w.position_m[:, :2] - w.position_m[first, :2]
    err = np.hypot(*(np.array(pos)[:, :2] - truth).T)[first:]
    waiting = np.array(waiting)[first:]
    assert waiting.sum() > 500
    assert np.sqrt(np.mean(err[waiting] ** 2)) <= 0.1
    off = Navigator(cfg.replace(**{"filter.clip_touchdown_max_ms": 0.0})).run(
        w.t_s, w.gyro_rad_s, w.accel_m_s2)
    err_off = np.hypot(*(off.position[first:, :2] - truth[first:]).T)
    assert np.sqrt(np.mean(err ** 2)) <= 1.05 * np.sqrt(np.mean(err_off ** 2)) + 0.01


def _jog_clipped_at_800():
    return simulate_walk(8, rate_hz=200.0, gait="jog", noise=NOISE, seed=5,
                         gyro_range_rad_s=math.radians(800.0), mounting_rpy_rad=(0.05, -0.1, 0.0))


def test_a_run_after_feed_released_a_waiting_swing_reports_the_navigated_state():
    """`push` while a swing waits for its fit (its state: the provisional strapdown), `feed`
    until the fit released it, then `run` on: every row of the run is the one-run's (before:
    a row navigated outside `PeakRepair` reported the released swing's provisional state,
    0.69 m off)."""
    w = _jog_clipped_at_800()
    t, g, a = w.t_s, w.gyro_rad_s, w.accel_m_s2
    whole = Navigator(NavConfig(), rate_hz=200.0).run(t, g, a)
    nav = Navigator(NavConfig(), rate_hz=200.0)
    k = 0
    while not nav.repair.waiting or len(nav.repair.waiting) < 5:
        nav.push(t[k], g[k], a[k])
        k += 1
    while nav.repair.waiting:
        assert nav.feed(t[k], g[k], a[k]) is None
        k += 1
    assert k < len(t) - 100 and nav.repair.touchdown_fits >= 1
    rest = nav.run(t[k:], g[k:], a[k:])
    assert np.abs(rest.position - whole.position[k:]).max() <= 1e-9
    assert np.array_equal(rest.aligned, whole.aligned[k:])


def test_chunks_cut_around_a_forward_time_jump_in_a_waiting_swing_match_one_run():
    """A 60 s forward time jump three rows into a chunk of four, inside a swing waiting for its
    fit: the chunk returns the jumped rows rejected (to be confirmed), the next chunk navigates
    them first and releases the swing unfitted (the gap); the rows after are the one-run's
    (before: 45 rows reported the released swing's provisional state, up to 0.73 m off, and 89
    were flagged aligned while the filter realigned)."""
    w = _jog_clipped_at_800()
    t, g, a = w.t_s.copy(), w.gyro_rad_s, w.accel_m_s2
    nav = Navigator(NavConfig(), rate_hz=200.0)
    nav.run(t[:1000], g[:1000], a[:1000])
    cut = 1000 + next(k for k in range(len(t) - 1000)
                      if nav.push(t[1000 + k], g[1000 + k], a[1000 + k])
                      and len(nav.repair.waiting) >= 20)
    t[cut + 3:] += 60.0
    one = Navigator(NavConfig(), rate_hz=200.0)
    whole = one.run(t, g, a)
    assert one.gaps == 1 and one.repair.touchdown_unfitted >= 1
    nav = Navigator(NavConfig(), rate_hz=200.0)
    parts = [nav.run(t[s:e], g[s:e], a[s:e])
             for s, e in ((0, cut + 1), (cut + 1, cut + 5), (cut + 5, len(t)))]
    late = slice(cut + 5, len(t))  # the rows after the chunk that held the jumped ones
    assert np.abs(parts[2].position - whole.position[late]).max() <= 1e-9
    assert np.array_equal(parts[2].aligned, whole.aligned[late])


def test_chunks_cut_inside_waiting_swings_and_copies_made_there_navigate_as_one_run():
    """`run` in chunks cut while a swing waits for its fit, the navigator pickled and
    deep-copied at cuts (its `PeakRepair.solver` is its own bound method: a copy's must be the
    copy's), and `push` row by row: the same states on every row as one `run` (1e-9)."""
    w = _jog_clipped_at_800()
    t, g, a = w.t_s, w.gyro_rad_s, w.accel_m_s2
    one = Navigator(NavConfig(), rate_hz=200.0)
    whole = one.run(t, g, a)
    assert one.repair.touchdown_fits >= 5
    nav = Navigator(NavConfig(), rate_hz=200.0)
    pushed, cuts, before = [], [], 0
    for k in range(len(t)):
        pushed.append(nav.push(t[k], g[k], a[k]).position_m)
        if before < 10 <= len(nav.repair.waiting):  # cut after the swing's 10th waiting row
            cuts.append(k + 1)
        before = len(nav.repair.waiting)
    assert np.abs(np.array(pushed) - whole.position).max() <= 1e-9
    assert len(cuts) >= 4
    nav, parts = Navigator(NavConfig(), rate_hz=200.0), []
    for i, (s, e) in enumerate(zip([0, *cuts], [*cuts, len(t)], strict=True)):
        parts.append(nav.run(t[s:e], g[s:e], a[s:e]))
        if i < len(cuts):
            assert len(nav.repair.waiting) >= 10
        if i in (1, 3):
            nav = pickle.loads(pickle.dumps(nav)) if i == 1 else copy.deepcopy(nav)
            assert nav.repair.solver.__self__ is nav
    for name in ("position", "velocity", "attitude", "position_covariance", "sigma_par"):
        got, want = np.concatenate([getattr(p, name) for p in parts]), getattr(whole, name)
        assert np.array_equal(np.isnan(got), np.isnan(want)), name  # (before the alignment)
        assert np.nanmax(np.abs(got - want)) <= 1e-9, name


def test_the_fitted_excess_covariance_is_the_least_squares_posterior_within_the_prior():
    """One run whose excess moves the window's mean velocity by j (m/s per rad) along north:
    with residual r and stated sigma s the posterior is (s^2 + |r|^2 / 2) / j^2, combined with
    the uniform prior (W T)^2 / 12 as information; a run the touchdown does not see keeps its
    prior; two runs seen along one direction only: their sum is known, each is not."""
    window, bound, s = 4, math.radians(20.0), 0.1
    prior = bound * bound / 12.0
    col = [3.0, 0.0, 0.0] * window
    post = s * s / 9.0
    assert _fitted_covariance([col], [0.0] * 12, window, [bound], s * s)[0, 0] == pytest.approx(
        prior * post / (prior + post), rel=1e-9)
    resid = [0.0, 0.3, 0.4] * window  # |r| = 0.5 m/s, 2 degrees of freedom left
    post = (s * s + 0.25 / 2.0) / 9.0
    assert _fitted_covariance([col], resid, window, [bound], s * s)[0, 0] == pytest.approx(
        prior * post / (prior + post), rel=1e-9)
    assert _fitted_covariance([[0.0] * 12], resid, window, [bound], s * s)[0, 0] == \
        pytest.approx(prior, rel=1e-9)
    both = _fitted_covariance([col, col], [0.0] * 12, window, [bound, bound], 0.01 ** 2)
    assert np.diag(both) == pytest.approx([prior / 2.0] * 2, rel=1e-2)  # each: half the prior
    assert both.sum() < 1e-2 * prior  # the sum A_1 + A_2: what the touchdown saw


def _fits_of(nav):
    """Every `PeakRepair.last_fit` of the navigator's runs (the instance's release wrapped)."""
    fits = []
    release = nav.repair._fit_and_release

    def logged(first, last):
        nav.repair.last_fit = None
        out = release(first, last)
        if nav.repair.last_fit is not None:
            fits.append(nav.repair.last_fit)
        return out

    nav.repair._fit_and_release = logged
    return fits


def test_the_fitted_excess_sigma_covers_its_error_on_simulated_clipped_runs():
    """Simulated jog / run swings clipped at 700-1000 deg/s, navigated by `Navigator` (the
    touchdown fit with the default filter.clip_fit_velocity_sigma_mps): the fitted excess A of
    each clipped run is within 3 sigma of the true excess (from the unclipped twin) on >= 95 %
    of the runs, while its sigma stays well below the uniform prior (the fit is informative),
    and the fitted clip's last sample carries the sigma and a position variance."""
    z, ratio = [], []
    for gait, clip_deg_s in (("jog", 800.0), ("run", 1000.0), ("run", 700.0)):
        for seed in (0, 1):
            clipped, truth = _clipped_and_true(gait, clip_deg_s, seed)
            nav = Navigator(NavConfig(), rate_hz=200.0)
            fits = _fits_of(nav)
            nav.run(clipped.t_s, clipped.gyro_rad_s, clipped.accel_m_s2)
            at_level = np.abs(clipped.gyro_rad_s) >= math.radians(clip_deg_s) * 0.995
            for f in fits:
                assert f["position_var_m2"] > 0.0
                for axis, t_last, got, sigma, bound in zip(
                        f["axes"], f["t_s"], f["fitted_rad"], f["sigma_rad"], f["bound_rad"],
                        strict=True):
                    e = int(np.searchsorted(clipped.t_s, t_last))
                    s = e
                    while s > 0 and at_level[s - 1, axis]:
                        s -= 1
                    true_excess = np.sum(np.abs(truth.gyro_rad_s[s:e + 1, axis])
                                         - np.abs(clipped.gyro_rad_s[s:e + 1, axis])) / 200.0
                    z.append(abs(got - true_excess) / sigma)
                    ratio.append(sigma / (bound / math.sqrt(12.0)))
    z = np.array(z)
    assert z.size > 100
    assert np.mean(z <= 3.0) >= 0.95
    assert np.median(ratio) < 0.25
