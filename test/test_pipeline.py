"""pipeline: the Navigator, the one streaming object behind the node and the bag tool.

Specification:
- `run` (arrays) and `push` (one sample) give the same numbers (1e-9), also across chunks;
- outputs are NED, metres, origin at the alignment rest; a walk north goes +x;
- noise-free walk with the true stance: horizontal drift < 0.1 % of distance at 400 Hz;
- Monte-Carlo consistency: over 50 seeded noisy walks the normalised estimation error squared
  (NEES) of the horizontal position at the end lies in its chi-square 95 % band; on simulated
  jogs with the IMU 0.1 m above the foot's rolling point the end stays inside 3 sigma as often
  as a consistent filter's would, and with the rolling-foot term off it does not;
- on a real walk (UMN right foot, motion capture) the default covariance holds >= 90 % of the
  reference points inside 3 sigma;
- the 15-state filter estimates IMU biases that the 9-state one cannot;
- bad samples (NaN/inf, time going backwards or repeating, values beyond the hard limits) are
  rejected by the input gate, counted, and never change the state; a sample at full scale is
  navigated, flagged clipped on its axes; a gap pauses navigation and re-aligns at the next
  rest, growing the position covariance by what the walker may have moved meanwhile
  (`input.gap_velocity_bound_mps`), and ``degraded`` holds until the next stance;
- the horizontal track, its covariance and the strides do not depend on which sensor axis
  points where (a walk and a clipped jog re-expressed in permuted sensor axes: the same track
  up to a rotation about the vertical, to rounding);
- with the default configuration (footfall detector) simulated walks, fast walks, jogs and runs
  navigate (end error < 0.5 % of distance), through the API and through the real replay path
  (a bag written by bagio, replayed by `replay_bag`, same stance decisions); with the gyro
  clipping at 800-1000 deg/s on 4-6 % of the samples stance is still found and the error stays
  under 5 % of distance, and with no range configured the running targets (RMSE <= 2 m, end
  <= 5 m) are met (ceiling learnt by the gate, peaks rebuilt by `clip_repair`); a clipped jog
  gives the same numbers pushed, run and in chunks cut inside a clip;
- time line: a stamp far in the future or past mid-walk is rejected alone; the stamps
  jumping back and staying back (a restarted driver, a looped bag) re-initialise the
  navigation at the confirming sample (then it equals a fresh navigator from there), or,
  with ``input.reset_on_time_jump`` false, stay rejected and counted; a first stamp an hour
  early is a forward jump (a gap), and the walk navigates;
- `run` without a rate refuses a first chunk whose stamps give none (RateUnknownError)
  before consuming anything;
- the analytic sigmas are NaN, never an exception, when the online gait estimate is one the
  equations cannot take; the sample rate inferred from jittery stamps is the true one.
"""

import math

import numpy as np
import pytest
from scipy import stats

from zupt_ros import NavConfig, Navigator
from zupt_ros.core import kernel
from zupt_ros.core.input_gate import JUMP_CONFIRM_SAMPLES
from zupt_ros.core.pipeline import RateUnknownError
from zupt_ros.core.sim import ImuNoise, simulate_walk

# The paper's setting: 9 error states, independent ZUPTs of noise w = 0.01 m/s, no heading
# kicks; a noisy MEMS-like IMU.
PAPER = NavConfig().replace(**{"filter.states": 9, "zupt.sigma_mps": 0.01,
                               "zupt.correlation_s": 0.0, "filter.gyro_scale_sigma": 0.0})
NOISY = PAPER.replace(**{"imu.gyro_arw_deg_rt_h": 2.0, "imu.accel_vrw_mg_rt_hz": 0.5})


def _noise(cfg):
    return ImuNoise(cfg.imu.arw_rad_per_sqrt_s, cfg.imu.vrw_m_s_per_sqrt_s)


def _push_all(nav, walk, rows=None):
    rows = range(len(walk.t_s)) if rows is None else rows
    return [nav.push(walk.t_s[k], walk.gyro_rad_s[k], walk.accel_m_s2[k]) for k in rows]


@pytest.mark.parametrize("kind", ["shoe", "adaptive"])
def test_batch_and_streaming_agree(kind):
    cfg = NOISY.replace(**{"detector.type": kind})
    walk = simulate_walk(25, rate_hz=200.0, noise=_noise(cfg), path="loop", seed=5)
    res = Navigator(cfg).run(walk.t_s, walk.gyro_rad_s, walk.accel_m_s2)
    states = _push_all(Navigator(cfg, rate_hz=res_rate(walk)), walk)
    assert np.abs(np.array([s.position_m for s in states]) - res.position).max() < 1e-9
    assert np.abs(np.array([s.velocity_mps for s in states]) - res.velocity).max() < 1e-9
    assert np.abs(np.array([s.position_covariance for s in states])
                  - res.position_covariance).max() < 1e-12
    assert np.array_equal(np.array([s.stance for s in states]), res.stance)
    for name in ("sigma_par", "sigma_perp", "sigma_par_analytic", "sigma_perp_analytic"):
        a = res.__dict__[name]
        b = np.array([getattr(s, name + "_m") for s in states])
        assert np.array_equal(np.isnan(a), np.isnan(b)), name
        assert np.nanmax(np.abs(a - b)) < 1e-9, name
    # `run` navigates in the compiled kernel (`kernel`), `push` in Python: equal to rounding
    assert np.abs(np.array([s.walking_direction_ne for s in states])
                  - res.walking_direction_ne).max() < 1e-9
    q = np.array([s.attitude_q_wxyz for s in states])
    assert np.abs(q - res.attitude).max() < 1e-9


def res_rate(walk):
    """The rate `run` infers: `estimate_rate_hz` of the first 20 stamps."""
    from zupt_ros.core.input_gate import estimate_rate_hz

    return estimate_rate_hz(walk.t_s[:20])


def test_run_in_chunks_equals_one_run():
    walk = simulate_walk(20, rate_hz=100.0, noise=_noise(NOISY), seed=6)
    whole = Navigator(NOISY).run(walk.t_s, walk.gyro_rad_s, walk.accel_m_s2)
    nav = Navigator(NOISY)
    cuts = [0, 7, 450, 1000, len(walk.t_s)]
    parts = [nav.run(walk.t_s[a:b], walk.gyro_rad_s[a:b], walk.accel_m_s2[a:b])
             for a, b in zip(cuts[:-1], cuts[1:], strict=True)]
    pos = np.concatenate([p.position for p in parts])
    assert np.abs(pos - whole.position).max() < 1e-9
    assert np.array_equal(np.concatenate([p.stance for p in parts]), whole.stance)


def test_push_continues_a_run_seamlessly():
    walk = simulate_walk(15, rate_hz=100.0, noise=_noise(NOISY), seed=7)
    whole = Navigator(NOISY).run(walk.t_s, walk.gyro_rad_s, walk.accel_m_s2)
    nav = Navigator(NOISY)
    half = len(walk.t_s) // 2
    nav.run(walk.t_s[:half], walk.gyro_rad_s[:half], walk.accel_m_s2[:half])
    states = _push_all(nav, walk, range(half, len(walk.t_s)))
    assert np.abs(np.array([s.position_m for s in states]) - whole.position[half:]).max() < 1e-9


def test_feed_is_push_without_the_state_and_state_builds_it_on_demand():
    walk = simulate_walk(12, rate_hz=100.0, noise=_noise(NOISY), seed=9)
    pushed, fed = Navigator(NOISY, rate_hz=100.0), Navigator(NOISY, rate_hz=100.0)
    assert fed.state() is None
    for k in range(len(walk.t_s)):
        a = pushed.push(walk.t_s[k], walk.gyro_rad_s[k], walk.accel_m_s2[k])
        # feed takes tuples of floats too (what the ROS node passes)
        assert fed.feed(walk.t_s[k], tuple(walk.gyro_rad_s[k].tolist()),
                        tuple(walk.accel_m_s2[k].tolist())) is None
        if k % 97 == 0 or k == len(walk.t_s) - 1:
            b = fed.state()
            assert b.t_s == a.t_s and b.stance == a.stance == fed.stance
            assert np.array_equal(b.position_m, a.position_m)
            assert np.array_equal(b.covariance, a.covariance)
            assert (b.sigma_par_m, b.sigma_perp_analytic_m) == (a.sigma_par_m,
                                                                a.sigma_perp_analytic_m)
    assert fed.aligned
    # a rejection is a reason, and a rejected push repeats the state of the last accepted one
    assert fed.feed(walk.t_s[-1], walk.gyro_rad_s[-1], walk.accel_m_s2[-1]) == (
        "time_not_increasing")
    assert fed.feed(walk.t_s[-1] + 0.01, [math.nan, 0, 0], walk.accel_m_s2[-1]) == "non_finite"
    rejected = fed.push(walk.t_s[-1] + 0.02, [0, 0, 0], [1e9, 0, 0])
    assert not rejected.accepted and rejected.rejection == "beyond_hard_limit"
    assert np.array_equal(rejected.position_m, fed.state().position_m)
    with pytest.raises(ValueError, match="3 components"):
        fed.feed(walk.t_s[-1] + 0.03, [0.0, 0.0], walk.accel_m_s2[-1])
    # a state built for a rejected first sample is not mistaken for a later accepted one's
    nav = Navigator(NOISY, rate_hz=100.0)
    assert nav.feed(1.0, [math.nan, 0, 0], [0, 0, -9.8]) == "non_finite"
    assert not nav.push(1.5, [100.0, 0, 0], [0, 0, -9.8]).accepted  # beyond the hard limit
    assert nav.feed(1.5, [0.0, 0.0, 0.0], [0.0, 0.0, -9.8]) is None
    assert nav.state().stance == nav.stance and nav.state().accepted
    with pytest.raises(ValueError, match="stance_velocity_mps"):
        Navigator(NOISY).run(walk.t_s, walk.gyro_rad_s, walk.accel_m_s2,
                             stance_velocity_mps=np.zeros((len(walk.t_s) + 1, 3)))


@pytest.mark.parametrize("path", ["straight", "loop"])
def test_noise_free_walk_drifts_less_than_a_thousandth_of_distance(path):
    walk = simulate_walk(60, rate_hz=400.0, path=path, mounting_rpy_rad=(0.1, -0.2, 0.0))
    res = Navigator(PAPER).run(walk.t_s, walk.gyro_rad_s, walk.accel_m_s2, stance=walk.stance)
    err = np.linalg.norm(res.position[:, :2] - walk.position_m[:, :2], axis=1)
    assert err.max() < 1e-3 * walk.distance_m()
    # NED: the straight walk heads north (+x), origin at the start
    if path == "straight":
        assert res.position[-1, 0] == pytest.approx(walk.position_m[-1, 0], abs=0.05)


def test_detected_stance_also_navigates_a_noisy_loop():
    walk = simulate_walk(60, rate_hz=200.0, path="loop", noise=_noise(NavConfig()), seed=9)
    res = Navigator(NavConfig()).run(walk.t_s, walk.gyro_rad_s, walk.accel_m_s2)
    closure = np.linalg.norm(res.position[-1, :2] - res.position[0, :2])
    assert closure < 0.01 * walk.distance_m()


def test_horizontal_nees_is_chi_square_consistent_over_50_walks():
    runs = 50
    nees = []
    for seed in range(runs):
        walk = simulate_walk(30, rate_hz=100.0, noise=_noise(NOISY), seed=seed,
                             mounting_rpy_rad=(0.1, -0.2, 0.0), path="loop")
        # the ZUPT pseudo-measurement noise is made real: the foot's stance velocity as seen
        # by the ZUPT is white with sigma w, exactly what the filter assumes
        zupt_noise = np.random.default_rng(1000 + seed).normal(
            0.0, NOISY.zupt.sigma_mps, (len(walk.t_s), 3))
        res = Navigator(NOISY).run(walk.t_s, walk.gyro_rad_s, walk.accel_m_s2,
                                   stance=walk.stance, stance_velocity_mps=zupt_noise)
        e = res.position[-1, :2] - walk.position_m[-1, :2]
        nees.append(float(e @ np.linalg.solve(res.position_covariance[-1, :2, :2], e)))
    lo, hi = stats.chi2.ppf([0.025, 0.975], 2 * runs) / runs
    assert lo < np.mean(nees) < hi, (np.mean(nees), lo, hi)


def _default_model_nees(seed: int, scale: str) -> float:
    """The final horizontal NEES of one 30-s loop (turning by 360 deg) drawn from the default
    filter's model: biases from the configured prior, bias random walks, ARW / VRW, a stance
    velocity of sigma w held for the correlation time (the filter's correlated-ZUPT model) plus
    one of sigma `zupt.stance_velocity_sigma_mps` common to each stance, and a gyro scale error
    of s = `filter.gyro_scale_sigma`: ``scale`` "heading" as the filter models it (a scale
    error of the rate about the vertical: one constant e ~ N(0, s^2) plus one e_k ~ N(0, s^2)
    per stride), "matrix" as a physical sensor has it (a constant scale / misalignment matrix M
    with entries N(0, s^2))."""
    cfg = NavConfig()
    imu, rate, s = cfg.imu, 100.0, cfg.filter.gyro_scale_sigma
    hold = max(1, int(round(cfg.zupt.correlation_s * rate)))
    rng = np.random.default_rng(2000 + seed)
    m = rng.normal(0.0, s, 9)
    heading = np.random.default_rng(3000 + seed)
    scale_error = ({"gyro_scale_misalignment": tuple(m)} if scale == "matrix" else
                   {"heading_rate_scale": heading.normal(0.0, s),
                    "heading_rate_scale_per_stride": tuple(heading.normal(0.0, s, 40))})
    noise = ImuNoise(imu.arw_rad_per_sqrt_s, imu.vrw_m_s_per_sqrt_s,
                     gyro_bias_rad_s=tuple(rng.normal(0, imu.gyro_bias_sigma_rad_s, 3)),
                     accel_bias_m_s2=tuple(rng.normal(0, imu.accel_bias_sigma_m_s2, 3)),
                     gyro_bias_rw_rad_s_per_sqrt_s=imu.gyro_bias_rw_rad_s_per_sqrt_s,
                     accel_bias_rw_m_s2_per_sqrt_s=imu.accel_bias_rw_m_s2_per_sqrt_s,
                     **scale_error)
    walk = simulate_walk(30, rate_hz=rate, noise=noise, seed=seed,
                         mounting_rpy_rad=(0.1, -0.2, 0.0), path="loop")
    n = len(walk.t_s)
    blocks = rng.normal(0.0, cfg.zupt.sigma_mps, (n // hold + 1, 3))
    zupt_noise = np.repeat(blocks, hold, axis=0)[:n]
    stance_index = np.cumsum(np.diff(walk.stance.astype(int), prepend=0) == 1)
    common = rng.normal(0.0, cfg.zupt.stance_velocity_sigma_mps, (n, 3))
    zupt_noise += common[stance_index]
    res = Navigator(cfg).run(walk.t_s, walk.gyro_rad_s, walk.accel_m_s2,
                             stance=walk.stance, stance_velocity_mps=zupt_noise)
    e = res.position[-1, :2] - walk.position_m[-1, :2]
    return float(e @ np.linalg.solve(res.position_covariance[-1, :2, :2], e))


def test_default_filter_nees_is_chi_square_consistent_over_50_walks():
    """The default filter (invariant, 15 states) on walks drawn from its own model
    (`_default_model_nees`): the mean horizontal position NEES after 30 s is in its band."""
    runs = 50
    nees = [_default_model_nees(seed, "heading") for seed in range(runs)]
    lo, hi = stats.chi2.ppf([0.025, 0.975], 2 * runs) / runs
    assert lo < np.mean(nees) < hi, (np.mean(nees), lo, hi)


def _five_minute_nees(seed: int) -> float:
    """The final horizontal NEES of one 300-s loop of the simulator's walk gait at 100 Hz,
    drawn from the default filter's model as `_default_model_nees` (biases from the prior,
    bias random walks, ARW / VRW, the heading-rate scale error) but with the stance velocity
    made real in the truth (`sim.with_stance_velocity`: the foot moves, the ZUPT measures
    zero, as in real use)."""
    import dataclasses

    from zupt_ros.core.sim import noise_from_model, with_stance_velocity

    cfg = NavConfig()
    s = cfg.filter.gyro_scale_sigma
    rng = np.random.default_rng(4000 + seed)
    heading = np.random.default_rng(5000 + seed)
    noise = dataclasses.replace(noise_from_model(cfg.imu, rng),
                                heading_rate_scale=heading.normal(0.0, s),
                                heading_rate_scale_per_stride=tuple(heading.normal(0.0, s, 300)))
    walk = simulate_walk(300, rate_hz=100.0, gait="walk", noise=noise, seed=seed,
                         mounting_rpy_rad=(0.1, -0.2, 0.0), path="loop")
    walk = with_stance_velocity(walk, rng, cfg.zupt.sigma_mps, cfg.zupt.correlation_s,
                                cfg.zupt.stance_velocity_sigma_mps)
    res = Navigator(cfg).run(walk.t_s, walk.gyro_rad_s, walk.accel_m_s2, stance=walk.stance)
    e = res.position[-1, :2] - walk.position_m[-1, :2]
    return float(e @ np.linalg.solve(res.position_covariance[-1, :2, :2], e))


def test_default_filter_is_not_overconfident_on_five_minute_loops():
    """Over 5 minutes a few ZUPTs exceed the innovation gate (its 1-in-1000 rate: about 5 per
    walk); each holds the biases and drops the heading's covariance with the vertical gyro
    bias, whose heading growth the filter then books per stride (`ekf.ZuptEkf`). Without that
    booking the mean NEES of these walks was 5.1 (`bench/nees_grid.py`, 20 seeds, band
    [1.22, 2.97]); asserted: not above the band."""
    runs = 20
    nees = [_five_minute_nees(seed) for seed in range(runs)]
    hi = stats.chi2.ppf(0.975, 2 * runs) / runs
    assert np.mean(nees) < hi, (np.mean(nees), hi)


def test_the_rolling_foot_term_covers_an_imu_above_the_rolling_point():
    """A simulated jog whose IMU sits h = 0.1 m above the point the foot rolls about in stance
    (`GaitSpec.roll_lever_m`; the preset rolls at 20 deg/s, strides come out about 1.8 % short),
    with the IMU errors drawn from the default's own model (biases from the prior, bias random
    walks, ARW / VRW, gyro scale / misalignment). The default configuration's rolling-foot term
    (`zupt.roll_lever_sigma_m` = 0.1 m, the same h as a one-sigma value) holds the end of
    the walk inside its 3-sigma ellipse as often as a consistent filter would (p = 0.989, a
    binomial margin at 0.1 %); with the term off the shortfall lies far outside it."""
    import dataclasses

    from zupt_ros.core.sim import GAITS, noise_from_model

    cfg, runs = NavConfig(), 30
    assert cfg.zupt.roll_lever_sigma_m == 0.1
    gait = dataclasses.replace(GAITS["jog"], roll_lever_m=0.1)
    inside = {0.1: 0, 0.0: 0}
    for seed in range(runs):
        rng = np.random.default_rng(100 + seed)
        noise = noise_from_model(cfg.imu, rng, cfg.filter.gyro_scale_sigma)
        w = simulate_walk(30, rate_hz=200.0, gait=gait, noise=noise, seed=seed,
                          mounting_rpy_rad=(0.05, -0.1, 0.0))
        for sigma_m in inside:
            res = Navigator(cfg.replace(**{"zupt.roll_lever_sigma_m": sigma_m})).run(
                w.t_s, w.gyro_rad_s, w.accel_m_s2)
            a = int(np.argmax(res.aligned))
            e = (res.position[-1, :2] - res.position[a, :2]) - (
                w.position_m[-1, :2] - w.position_m[a, :2])
            d2 = float(e @ np.linalg.solve(res.position_covariance[-1, :2, :2], e))
            inside[sigma_m] += d2 <= 9.0
    floor = stats.binom.ppf(0.001, runs, 1.0 - math.exp(-4.5))  # 27 of 30
    assert inside[0.1] >= floor, inside
    assert inside[0.0] <= runs // 2, inside


def test_default_filter_is_not_overconfident_with_a_scale_misalignment_matrix():
    """With a physical gyro error, a constant 3x3 scale / misalignment matrix M of 1 % per
    entry, the filter's scale term (the rate about the vertical) is a bound on this walk, not
    a match: the heading error of M is sum_ij M_ij A_ij (A = int u w^T dt, u the vertical in
    the sensor frame), whose variance s^2 ||A||_F^2 is 0.77 s^2 D^2 here (the foot turns while
    pitched by up to 30 deg). Before the net-turn term the mean NEES was 3.7 (over-confident);
    asserted: not above the band."""
    runs = 50
    nees = [_default_model_nees(seed, "matrix") for seed in range(runs)]
    hi = stats.chi2.ppf(0.975, 2 * runs) / runs
    assert np.mean(nees) < hi, (np.mean(nees), hi)


def test_fifteen_states_estimate_biases():
    cfg9 = NOISY
    cfg15 = NOISY.replace(**{"filter.states": 15, "imu.gyro_bias_sigma_deg_h": 200.0,
                             "imu.accel_bias_sigma_ug": 20000.0})
    bias_g = (0.0, 0.0, math.radians(150.0 / 3600.0))
    bias_a = (0.05, -0.05, 0.0)
    noise = ImuNoise(NOISY.imu.arw_rad_per_sqrt_s, NOISY.imu.vrw_m_s_per_sqrt_s,
                     gyro_bias_rad_s=bias_g, accel_bias_m_s2=bias_a)
    walk = simulate_walk(60, rate_hz=100.0, noise=noise, seed=21)
    nav15 = Navigator(cfg15)
    res15 = nav15.run(walk.t_s, walk.gyro_rad_s, walk.accel_m_s2, stance=walk.stance)
    res9 = Navigator(cfg9).run(walk.t_s, walk.gyro_rad_s, walk.accel_m_s2, stance=walk.stance)
    err15 = np.linalg.norm(res15.position[-1, :2] - walk.position_m[-1, :2])
    err9 = np.linalg.norm(res9.position[-1, :2] - walk.position_m[-1, :2])
    assert err15 < err9
    # At rest a horizontal accelerometer bias looks like tilt; only the swing's pitching makes
    # it (weakly) observable: its variance shrinks, but well above the ZUPT-observed states.
    assert nav15.ekf.cov[12, 12] < cfg15.imu.accel_bias_sigma_m_s2**2


@pytest.mark.parametrize(("roll_deg", "pitch_deg", "bias_m_s2"), [
    (5.0, -3.0, (0.05, -0.03, 0.02)), (-20.0, 10.0, (-0.04, 0.06, 0.0))])
def test_levelling_on_a_biased_accelerometer_tilts_by_l_b_and_the_prior_says_so(
        roll_deg, pitch_deg, bias_m_s2):
    """A still IMU whose accelerometer reads the true specific force plus a bias b (body): the
    levelled attitude is off by the nav-frame tilt e_xy = L b, L = [[0, 1/g, 0], [-1/g, 0, 0]]
    C_bn (e: the correction the filter feeds back, C_true = (I + [e x]) C_est), and the
    15-state prior carries exactly that: cov(tilt, b_a) = L P_ba, var(tilt) >= L P_ba L^T."""
    from zupt_ros.core.ekf import quaternion_to_dcm_tuple
    from zupt_ros.core.so3 import euler_to_dcm

    g = 9.80665
    c_true = euler_to_dcm(math.radians(roll_deg), math.radians(pitch_deg), 0.3)
    f = c_true.T @ np.array([0.0, 0.0, -g]) + np.array(bias_m_s2)
    n = 400
    nav = Navigator(NavConfig())
    nav.run(np.arange(n) / 200.0, np.zeros((n, 3)), np.tile(f, (n, 1)))
    c_est = quaternion_to_dcm_tuple(nav.ekf.q)
    down = c_est @ c_true.T @ np.array([0.0, 0.0, 1.0])  # the true down in the estimated nav
    e_xy = np.array([down[1], -down[0]])  # (I + [e x]) z = true down: e x z = (e_y, -e_x, 0)
    lev = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]) / g @ c_est
    assert np.linalg.norm(e_xy) > 3e-3  # a real tilt error, not 0
    np.testing.assert_allclose(e_xy, lev @ np.array(bias_m_s2), atol=2e-5)
    cov = nav.ekf.cov
    np.testing.assert_allclose(cov[0:2, 12:15], lev @ cov[12:15, 12:15], rtol=0.05, atol=1e-9)
    assert np.all(np.diag(cov[0:2, 0:2]) >= np.diag(lev @ cov[12:15, 12:15] @ lev.T) * 0.95)


def test_zaru_observes_the_gyro_bias():
    """With ZARU the gyro bias is estimated to within 4 of the filter's own sigmas (400 Hz).

    At 100 Hz the simulated heel-off's angular acceleration leaves a trapezoid-rule pitch error of
    about 0.08 deg per stride, which the filter books as a pitch-axis gyro bias: a real
    discretisation effect of low rates, so this check runs at 400 Hz where it is 16x smaller.
    """
    cfg = NOISY.replace(**{"filter.states": 15, "zupt.zaru": True, "zupt.zaru_sigma_deg_s": 0.67,
                           "imu.gyro_bias_sigma_deg_h": 500.0})  # ZARU noise = gyro sample noise
    bias_g = np.radians([0.1, -0.05, 0.08])
    walk = simulate_walk(30, rate_hz=400.0, noise=ImuNoise(
        NOISY.imu.arw_rad_per_sqrt_s, NOISY.imu.vrw_m_s_per_sqrt_s, gyro_bias_rad_s=bias_g),
        seed=22)
    nav = Navigator(cfg)
    nav.run(walk.t_s, walk.gyro_rad_s, walk.accel_m_s2, stance=walk.stance)
    sigma = np.sqrt(np.diag(nav.ekf.cov)[9:12])
    assert np.all(np.abs(np.array(nav.ekf.bg) - bias_g) < 4 * sigma)
    assert np.all(sigma < np.radians(0.01))  # and that is a real measurement, not a wide prior


def test_bad_samples_are_rejected_counted_and_do_not_touch_the_state():
    walk = simulate_walk(12, rate_hz=100.0, noise=_noise(NOISY), seed=8)
    t, g, a = walk.t_s.copy(), walk.gyro_rad_s.copy(), walk.accel_m_s2.copy()
    clean = Navigator(NOISY).run(t, g, a)
    bad_t, bad_g, bad_a = list(t), list(g), list(a)
    # insert bad rows after row 600: NaN, inf, a repeated stamp, a stamp 3 s in the past (a
    # time outlier), gyros beyond the hard limit (physically impossible)
    inserts = [(t[600], [np.nan, 0, 0], a[600]), (t[600] + 0.001, g[600], [np.inf, 0, 0]),
               (t[600], g[600], a[600]), (t[300], g[600], a[600]),
               (t[600] + 0.002, [100.0, 0, 0], a[600]),
               (t[600] + 0.003, [1e308, 1e308, 1e308], a[600])]  # huge but finite
    for i, (tt, gg, aa) in enumerate(inserts):
        bad_t.insert(601 + i, tt)
        bad_g.insert(601 + i, np.asarray(gg, float))
        bad_a.insert(601 + i, np.asarray(aa, float))
    nav = Navigator(NOISY)
    res = nav.run(np.array(bad_t), np.array(bad_g), np.array(bad_a))
    assert nav.rejections == {"non_finite": 2, "time_not_increasing": 1, "time_outlier": 1,
                              "time_jump_start": 0,
                              "beyond_hard_limit": 2, "invalid_stamp": 0,
                              "frame_id_changed": 0, "rate_unknown": 0}
    assert res.accepted.sum() == len(t)
    assert np.abs(res.position[res.accepted] - clean.position).max() < 1e-9
    # a rejected row repeats the last good state
    assert np.array_equal(res.position[601], res.position[600])
    assert np.isfinite(res.position).all()
    # streaming: the same
    nav2 = Navigator(NOISY, rate_hz=100.0)
    for k in range(len(bad_t)):
        s = nav2.push(bad_t[k], bad_g[k], bad_a[k])
        if 601 <= k < 607:
            assert not s.accepted and s.rejection is not None
    assert nav2.rejections == nav.rejections


def test_a_sample_at_full_scale_is_navigated_and_flagged_clipped_on_its_axes():
    """A gyro z at the 2000 deg/s full scale and an accel x at 16 g mid-swing: accepted (not
    rejected), counted per axis, flagged in NavResult.clipped_gyro; push and run agree."""
    walk = simulate_walk(12, rate_hz=100.0, noise=_noise(NOISY), seed=8)
    g, a = walk.gyro_rad_s.copy(), walk.accel_m_s2.copy()
    k = next(i for i in range(500, len(g)) if not walk.stance[i])
    g[k, 2] = NOISY.imu.gyro_range_rad_s
    a[k + 1, 0] = -NOISY.imu.accel_range_m_s2 - 1.0
    nav = Navigator(NOISY)
    res = nav.run(walk.t_s, g, a)
    assert res.accepted.all() and sum(nav.rejections.values()) == 0
    assert res.clipped_gyro[k].tolist() == [False, False, True]
    assert res.clipped_gyro.sum() == 1
    assert nav.clipped == {"clipped_gyro_x": 0, "clipped_gyro_y": 0, "clipped_gyro_z": 1,
                           "clipped_accel_x": 1, "clipped_accel_y": 0, "clipped_accel_z": 0}
    pushed = Navigator(NOISY, rate_hz=nav.sample_rate_hz)
    states = [pushed.push(walk.t_s[i], g[i], a[i]) for i in range(len(g))]
    assert pushed.clipped == nav.clipped
    assert np.abs(states[-1].position_m - res.position[-1]).max() < 1e-9


def test_a_gap_pauses_navigation_and_realigns_keeping_position():
    walk = simulate_walk(20, rate_hz=100.0, noise=_noise(NOISY), seed=10)
    t = walk.t_s.copy()
    # drop 0.5 s of samples in the middle of the walk
    keep = (t < 10.0) | (t >= 10.5)
    nav = Navigator(NOISY)
    res = nav.run(t[keep], walk.gyro_rad_s[keep], walk.accel_m_s2[keep])
    assert nav.gaps == 1
    assert res.aligned[-1]
    assert not res.aligned.all()  # paused until the next rest
    before = res.position[np.flatnonzero(t[keep] < 10.0)[-1]]
    after = res.position[np.flatnonzero(t[keep] >= 10.5)[0]]
    assert np.array_equal(before, after)
    assert np.isfinite(res.position).all()


def test_a_5_s_gap_mid_walk_grows_the_covariance_so_the_error_after_it_stays_within_3_sigma():
    """The walker keeps walking through a 5 s gap (no samples): the displacement is unknown.
    At the re-alignment each position axis gets variance (input.gap_velocity_bound_mps x the
    unknown time)^2 / 4, so the end error (about 7 m) is within 3 sigma on every seed; without
    the growth (bound 0) it is far outside. ``degraded`` holds from the gap until the first
    stance after a swing once navigation resumes."""
    cfg = NavConfig()
    for seed in range(5):
        walk = simulate_walk(20, rate_hz=100.0, noise=_noise(cfg), seed=seed)
        keep = (walk.t_s < 8.0) | (walk.t_s >= 13.0)
        t, g, a = walk.t_s[keep], walk.gyro_rad_s[keep], walk.accel_m_s2[keep]
        truth = walk.position_m[keep]
        for bound, inside in ((cfg.input.gap_velocity_bound_mps, True), (0.0, False)):
            nav = Navigator(cfg.replace(**{"input.gap_velocity_bound_mps": bound}))
            resumed = np.flatnonzero(t >= 13.0)[0] + 80  # re-aligned, before the next stance
            head = nav.run(t[:resumed], g[:resumed], a[:resumed])
            assert nav.gaps == 1 and head.aligned[-1] and nav.degraded
            res = nav.run(t[resumed:], g[resumed:], a[resumed:])
            assert not nav.degraded
            start = truth[np.argmax(head.aligned), :2]
            err = res.position[-1, :2] - (truth[-1, :2] - start)
            assert np.linalg.norm(err) > 5.0  # the walk through the gap is not seen
            d = math.sqrt(err @ np.linalg.solve(res.position_covariance[-1][:2, :2], err))
            assert (d < 3.0) == inside, (seed, bound, d)


@pytest.mark.parametrize("yaw_enu_deg, direction_ne", [(90.0, (1.0, 0.0)), (0.0, (0.0, 1.0)),
                                                       (180.0, (0.0, -1.0))])
def test_initial_yaw_is_an_enu_yaw(yaw_enu_deg, direction_ne):
    """A walk along the sensor's x axis goes where alignment.initial_yaw_deg (ENU,
    counter-clockwise from east) points: 90 north, 0 east, 180 west (in NED: +x, +y, -y)."""
    walk = simulate_walk(n_strides=6, rate_hz=100.0, seed=2)  # truth: sensor x forward
    cfg = PAPER.replace(**{"alignment.initial_yaw_deg": yaw_enu_deg})
    res = Navigator(cfg).run(walk.t_s, walk.gyro_rad_s, walk.accel_m_s2, stance=walk.stance)
    end = res.position[-1, :2]
    distance = np.linalg.norm(walk.position_m[-1, :2])
    np.testing.assert_allclose(end / distance, direction_ne, atol=0.01)


def test_clear_errors_for_misuse():
    nav = Navigator(NavConfig())
    with pytest.raises(ValueError, match="sample rate"):
        nav.push(0.0, [0, 0, 0], [0, 0, -9.8])
    with pytest.raises(ValueError, match="expected t"):
        Navigator(NavConfig()).run(np.zeros(5), np.zeros((5, 3)), np.zeros((4, 3)))


def test_before_alignment_outputs_are_the_origin_and_nan_sigmas():
    walk = simulate_walk(5, rate_hz=100.0, seed=1)
    res = Navigator(NavConfig()).run(walk.t_s, walk.gyro_rad_s, walk.accel_m_s2)
    first = np.argmax(res.aligned)
    assert first > 0
    assert np.all(res.position[:first] == 0.0)
    assert np.isnan(res.sigma_par[:first]).all()
    assert np.isfinite(res.sigma_par[first:]).all()


def test_rejected_rows_repeat_the_last_sigmas_even_with_a_nan_or_old_stamp():
    walk = simulate_walk(n_strides=10, rate_hz=100.0, noise=_noise(NOISY), seed=12)
    t = walk.t_s.copy()
    t[-150] = np.nan
    t[-120] = 0.5  # a stamp from the past
    res = Navigator(NOISY).run(t, walk.gyro_rad_s, walk.accel_m_s2)
    for k in (-150, -120):
        assert not res.accepted[k]
        assert res.sigma_par_analytic[k] == res.sigma_par_analytic[k - 1]
        assert res.sigma_par[k] == res.sigma_par[k - 1]


def test_reset_forgets_a_rate_inferred_by_run():
    slow = simulate_walk(n_strides=4, rate_hz=100.0, seed=13)
    fast = simulate_walk(n_strides=4, rate_hz=400.0, seed=13)
    nav = Navigator(NOISY)
    nav.run(slow.t_s, slow.gyro_rad_s, slow.accel_m_s2)
    nav.reset()
    again = nav.run(fast.t_s, fast.gyro_rad_s, fast.accel_m_s2)
    fresh = Navigator(NOISY).run(fast.t_s, fast.gyro_rad_s, fast.accel_m_s2)
    assert np.array_equal(again.position, fresh.position)


def test_an_alignment_rest_never_spans_a_gap():
    t = np.array([0.0, 0.01, 0.02, 1.02, 1.03, 1.04])
    gyro = np.zeros((6, 3))
    accel = np.tile([0.0, 0.0, -9.81], (6, 1))
    res = Navigator(NOISY, rate_hz=100.0).run(t, gyro, accel,
                                              stance=[True, True, True, False, False, False])
    assert not res.aligned.any()


def test_an_empty_chunk_gives_empty_arrays():
    nav = Navigator(NOISY)
    res = nav.run(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)))
    assert len(res) == 0 and res.position.shape == (0, 3)


@pytest.mark.parametrize("pitch_deg", [0.0, 89.9])
def test_realignment_after_a_gap_keeps_the_heading_for_any_mounting(pitch_deg):
    """A gap during a stance loses no motion: re-levelling by the smallest rotation keeps the
    heading even with the sensor x axis nearly vertical (where an Euler yaw is ill-defined)."""
    walk = simulate_walk(n_strides=20, rate_hz=100.0, seed=1, noise=_noise(NOISY),
                         mounting_rpy_rad=(0.3, math.radians(pitch_deg), 0.0))
    no_gap = Navigator(NOISY).run(walk.t_s, walk.gyro_rad_s, walk.accel_m_s2, stance=walk.stance)
    onsets = np.flatnonzero(np.diff(walk.stance.astype(int)) == 1) + 1
    t = walk.t_s.copy()
    t[onsets[10] + 5:] += 0.5  # a 0.5 s gap in the middle of the 11th stance
    nav = Navigator(NOISY)
    res = nav.run(t, walk.gyro_rad_s, walk.accel_m_s2, stance=walk.stance)
    assert nav.gaps == 1
    # the gap costs no more than a few centimetres against the same walk without it
    assert np.linalg.norm(res.position[-1, :2] - no_gap.position[-1, :2]) < 0.05


def test_the_default_filter_is_invariant_and_nine_states_are_the_papers_standard_ekf():
    assert Navigator(NavConfig()).ekf.formulation == "invariant"
    assert Navigator(NavConfig().replace(**{"filter.formulation": "standard"})).ekf.formulation \
        == "standard"
    assert Navigator(PAPER).ekf.formulation == "standard"
    assert Navigator(NavConfig().replace(**{"filter.states": 9})).ekf.n == 9


def test_a_gap_keeps_the_rolling_foots_stride_sum():
    """A gap re-initialises the filter on the same track (`Navigator._initialize`): the
    rolling foot's stride sum u (`ZuptEkf.zero_velocity_update`) goes on, one lever for the
    whole walk, short only of the strides the gap and the re-alignment cut."""
    walk = simulate_walk(40.0, rate_hz=100.0, gait="walk", seed=5)  # straight north
    keep = np.ones(len(walk.t_s), dtype=bool)
    keep[2000:2050] = False
    u = {}
    for name, rows in (("whole", slice(None)), ("gap", keep)):
        nav = Navigator(NavConfig())
        nav.run(walk.t_s[rows], walk.gyro_rad_s[rows], walk.accel_m_s2[rows])
        u[name] = (nav.ekf._roll_u[0], nav.gaps)
    assert u["gap"][1] == 1 and u["whole"][1] == 0
    assert 0.0 < 0.85 * u["whole"][0] < u["gap"][0] < u["whole"][0]  # toe down: north


def test_the_rolling_foots_term_is_off_with_the_papers_nine_states():
    """`zupt.roll_lever_sigma_m` is a 15-state term: with 9 states (the paper's model) a foot
    rolling in stance gives the covariance of the filter without it; with 15 it adds."""
    walk = simulate_walk(20.0, rate_hz=100.0, gait="walk", seed=5)
    off = {"zupt.roll_lever_sigma_m": 0.0}
    p = {}
    for states in (9, 15):
        cfg = NavConfig().replace(**{"filter.states": states})
        p[states] = [Navigator(c).run(walk.t_s, walk.gyro_rad_s, walk.accel_m_s2)
                     .position_covariance[-1] for c in (cfg, cfg.replace(**off))]
    np.testing.assert_array_equal(p[9][0], p[9][1])
    assert p[15][0][0, 0] > 1.2 * p[15][1][0, 0]


# ---------------------------------------------------------------------------------------------
# Every gait, clipped gyros, the replay path

GAIT_NOISE = ImuNoise(math.radians(0.5) / 60.0, 0.2e-3 * 9.80665)  # 0.5 deg/sqrt(h), 0.2 mg/rtHz


def _horizontal_errors(walk, position, aligned):
    first = int(np.argmax(aligned))
    truth = walk.position_m[first:, :2] - walk.position_m[first, :2]
    return np.hypot(*(position[first:, :2] - truth).T)


def _navigate(gait, seed, clip_deg_s=None, seconds=40):
    clip = None if clip_deg_s is None else math.radians(clip_deg_s)
    w = simulate_walk(seconds, rate_hz=200.0, gait=gait, noise=GAIT_NOISE, seed=seed,
                      gyro_range_rad_s=clip, mounting_rpy_rad=(0.05, -0.1, 0.0))
    res = Navigator(NavConfig()).run(w.t_s, w.gyro_rad_s, w.accel_m_s2)
    return w, res, _horizontal_errors(w, res.position, res.aligned)


@pytest.mark.parametrize("gait", ["walk", "fast_walk", "jog", "run"])
def test_every_gait_navigates_with_the_default_configuration(gait):
    for seed in (1, 2):
        w, _, err = _navigate(gait, seed)
        rmse = float(np.sqrt(np.mean(err**2)))
        assert rmse <= 0.002 * w.distance_m() and err[-1] <= 0.005 * w.distance_m(), (
            f"{gait} seed {seed}: {rmse:.3f} / {err[-1]:.3f} m over {w.distance_m():.0f} m")


def _axes(spec: str) -> np.ndarray:
    """The signed axis permutation b' = R b named by ``spec`` ('+z+x+y': x' = z, y' = x,
    z' = y)."""
    r = np.zeros((3, 3))
    for i in range(3):
        r[i, "xyz".index(spec[2 * i + 1])] = 1.0 if spec[2 * i] == "+" else -1.0
    assert np.linalg.det(r) == pytest.approx(1.0)
    return r


@pytest.mark.parametrize(("gait", "clip_deg_s"), [("walk", None), ("jog", 800.0)])
def test_the_horizontal_track_does_not_depend_on_which_sensor_axis_points_where(gait,
                                                                                clip_deg_s):
    """The same walk re-expressed in a permuted sensor frame (gyro' = R gyro, accel' = R accel,
    R a signed axis permutation with det +1: x up, x across, upside down) navigates to the same
    horizontal track up to one rotation about the vertical (the start heading is the sensor
    x axis's, `alignment.initial_yaw_deg`), with the same covariance eigenvalues and strides,
    to rounding: no detector, clip ceiling, alignment or noise term reads a particular axis.
    With clipped gyros the flat tops stay on an axis (their sign may flip). (The gyro scale
    error's per-step turn read as the Euler yaw of the sensor x axis: the jog's tracks 4 mm
    apart, the walk's covariance 1 % off; on the real recordings the RMSE moved by up to 7 mm
    on walks and 0.44 m on a run; bench/mounting_robustness.py.)"""
    clip = None if clip_deg_s is None else math.radians(clip_deg_s)
    w = simulate_walk(30, rate_hz=200.0, gait=gait, noise=GAIT_NOISE, seed=4, path="loop",
                      gyro_range_rad_s=clip, mounting_rpy_rad=(0.05, -0.1, 0.0))
    runs = {}
    for spec in ("+x+y+z", "+z+x+y", "-y+x+z", "+x-y-z"):
        r = _axes(spec)
        nav = Navigator(NavConfig())
        res = nav.run(w.t_s, w.gyro_rad_s @ r.T, w.accel_m_s2 @ r.T)
        clips = np.abs(r).T @ [res.clipped[f"clipped_gyro_{a}"] for a in "xyz"]
        runs[spec] = (res, nav.gait.strides, clips)
    ref, strides, clips = runs["+x+y+z"]
    assert strides > 10 and (clip is None) == (clips.sum() == 0)
    p_ref = ref.position[ref.aligned, :2]
    for spec, (res, n, c) in runs.items():
        assert n == strides and np.array_equal(c, clips), spec
        np.testing.assert_array_equal(res.aligned, ref.aligned)
        p = res.position[res.aligned, :2]
        u, _, vt = np.linalg.svd(p_ref.T @ p)  # the rotation about the vertical, p ~ p_ref R^T
        rot = (u @ vt).T
        assert np.linalg.det(rot) > 0
        assert np.abs(p - p_ref @ rot.T).max() < 1e-6, spec
        for k in (len(ref) // 2, -1):
            np.testing.assert_allclose(np.linalg.eigvalsh(res.position_covariance[k][:2, :2]),
                                       np.linalg.eigvalsh(ref.position_covariance[k][:2, :2]),
                                       rtol=1e-6, err_msg=spec)


@pytest.mark.parametrize("bag", ["koroglu-running/SensorConnectData_51_bag",
                                 "umn-dual-foot-mocap/imuMeasRight_bag"])
def test_a_real_recording_in_permuted_sensor_axes_navigates_the_same_track(data_dir, bag):
    """The same on two whole real recordings (a clipped run, a walk with turns), whose feet,
    unlike the simulator's, land at a different tilt every stance: the track with the sensor x
    axis made vertical, or y made x, is the native one rotated about the vertical, to rounding
    (while the scale error's turn was the Euler yaw of the sensor x axis, the tracks were up to
    0.11 m apart on run 51 and 12 mm on the UMN walk)."""
    from zupt_ros.io import bagio

    rec = bagio.read_imu_bag(data_dir / bag)
    tracks = {}
    for spec in ("+x+y+z", "+z+x+y", "-y+x+z"):
        r = _axes(spec)
        res = Navigator(NavConfig()).run(rec.t_s, rec.gyro_rad_s @ r.T, rec.accel_m_s2 @ r.T)
        tracks[spec] = (res.position[res.aligned, :2], res.position_covariance[-1][:2, :2])
    p_ref, cov_ref = tracks["+x+y+z"]
    for spec, (p, cov) in tracks.items():
        assert p.shape == p_ref.shape, spec
        u, _, vt = np.linalg.svd(p_ref.T @ p)
        rot = (u @ vt).T
        assert np.abs(p - p_ref @ rot.T).max() < 1e-6, spec
        np.testing.assert_allclose(np.linalg.eigvalsh(cov), np.linalg.eigvalsh(cov_ref),
                                   rtol=1e-6, err_msg=spec)


@pytest.mark.parametrize(("gait", "clip_deg_s"), [("jog", 800.0), ("run", 1000.0)])
def test_a_clipped_run_navigates_within_the_running_targets(gait, clip_deg_s):
    """The ceiling is learnt from the flat tops and the clipped peaks are rebuilt
    (`clip_repair`), with no range configured."""
    w, _, err = _navigate(gait, 1, clip_deg_s)
    clipped = (np.abs(w.gyro_rad_s) >= math.radians(clip_deg_s)).any(axis=1).mean()
    assert 0.03 < clipped < 0.08
    assert float(np.sqrt(np.mean(err**2))) <= 2.0 and err[-1] <= 5.0


@pytest.mark.parametrize(("gait", "clip_deg_s"), [("jog", 800.0), ("run", 1000.0)])
def test_with_clipped_gyros_the_footfalls_still_bound_the_error(gait, clip_deg_s):
    """Stance is still found on the clipped run, so the INS never runs free: the error stays
    at metres after 100-160 m (a free INS: hundreds of metres, as SHOE on real runs)."""
    w, res, err = _navigate(gait, 1, clip_deg_s)
    assert res.stance[w.stance].mean() > 0.5
    assert float(np.sqrt(np.mean(err**2))) <= 0.05 * w.distance_m()


def test_a_jog_navigates_through_the_real_replay_path(tmp_path):
    from zupt_ros.cli.replay import replay_bag
    from zupt_ros.io import bagio

    w = simulate_walk(20, rate_hz=200.0, gait="jog", noise=GAIT_NOISE, seed=3,
                      mounting_rpy_rad=(0.05, -0.1, 0.0))
    bag = tmp_path / "jog"
    # Stamps as a driver gives them (a stamp of 0 is rejected by the input gate); the replay's
    # time base is seconds since the first stamp, which is the simulator's own clock.
    bagio.write_walk_bag(w, bag, tmp_path / "truth.csv", stamp_offset_s=1000.0)
    out = tmp_path / "out"
    out.mkdir()
    res = replay_bag(bag, out, NavConfig(), keep_arrays=True, write_report=False)
    a = res.arrays
    api = Navigator(NavConfig()).run(w.t_s, w.gyro_rad_s, w.accel_m_s2)
    assert sum(res.summary["rejections"].values()) == 0
    assert np.array_equal(a["stance"], api.stance)  # the same detector decisions
    err = _horizontal_errors(w, a["position"], a["aligned"])
    assert err[-1] <= 0.005 * w.distance_m()
    assert res.summary["strides"] >= 20


@pytest.mark.parametrize(("states", "correlation_s", "sigma_mps"), [
    (15, None, None), (9, None, None), (15, 0.0, None), (15, 0.047, None), (9, 0.03, 1e-5)])
def test_the_zupt_rates_of_all_gait_estimates_at_once_are_those_of_each(states, correlation_s,
                                                                        sigma_mps):
    """`Navigator._zupt_rates` (the batch of a `run`) equals `_zupt_rate` of each snapshot,
    bit for bit, NaN where it is NaN: unknown gait, stance >= stride, < 1 ZUPT per stance,
    decimated ZUPTs (correlation time), strides above `ekf.MAX_STRIDE_S`, the smallest ZUPT
    sigma."""
    kw = {"filter.states": states}
    if correlation_s is not None:
        kw["zupt.correlation_s"] = correlation_s
    if sigma_mps is not None:
        kw["zupt.sigma_mps"] = sigma_mps
    nav = Navigator(NavConfig().replace(**kw), rate_hz=100.0)
    rng = np.random.default_rng(3)
    snaps = [(float(rng.uniform(0.3, 3.0)), float(rng.uniform(0.0, 1.0)),
              float(rng.uniform(0.0, 2.0)), 1.0, 0.0, float(rng.choice([25.0, 100.0, 800.0])))
             for _ in range(300)]
    snaps += [(math.nan, math.nan, math.nan, 1.0, 0.0, 100.0), (1.0, 0.5, 1.3, 1.0, 0.0, math.nan),
              (1.0, 1.0, 1.3, 1.0, 0.0, 100.0), (1.0, 0.00999, 1.3, 1.0, 0.0, 100.0),
              (1.0, 0.5, -1.0, 1.0, 0.0, 100.0), (4.0, 0.6, 0.4, 1.0, 0.0, 200.0),
              (1.0, 0.5, math.inf, 1.0, 0.0, 100.0)]
    want = np.array([nav._zupt_rate(s) for s in snaps])
    assert np.array_equal(nav._zupt_rates(snaps), want, equal_nan=True)
    assert np.isnan(want).any() and np.isfinite(want).sum() > 100


def test_the_analytic_sigmas_are_nan_not_an_error_for_a_one_sample_stance():
    nav = Navigator(NavConfig(), rate_hz=100.0)
    # median stance 0.00999 s at 100 Hz: stance * rate < 1 (what eq. 11 cannot take)
    assert math.isnan(nav._zupt_rate((1.0, 0.00999, 1.3, 1.0, 0.0, 100.0)))
    assert nav.analytic_validity() is None  # no gait yet
    w = simulate_walk(20, rate_hz=100.0, gait="run", noise=GAIT_NOISE, seed=4)
    nav = Navigator(NavConfig())
    res = nav.run(w.t_s, w.gyro_rad_s, w.accel_m_s2)  # never raises from the data
    assert np.isfinite(res.sigma_par_analytic[-1])


def test_the_rate_of_jittery_stamps_is_the_true_rate():
    """Stamps bunched in pairs (steps of 1 us, then 2 periods less 1 us): the median single step
    is wrong, the median of 10-sample spans is right."""
    w = simulate_walk(10, rate_hz=200.0, seed=5)
    t = w.t_s.copy()
    t[1::2] = t[0:-1:2] + 1e-6
    nav = Navigator(NavConfig())
    nav.run(t, w.gyro_rad_s, w.accel_m_s2)
    assert nav._rate_hint == pytest.approx(200.0, rel=0.01)


def test_a_future_or_past_stamp_mid_walk_is_rejected_alone():
    walk = simulate_walk(12, rate_hz=100.0, noise=_noise(NOISY), seed=31)
    clean = Navigator(NOISY, rate_hz=100.0).run(walk.t_s, walk.gyro_rad_s, walk.accel_m_s2)
    for k, shift in ((600, 1000.0), (700, -3600.0)):
        t = walk.t_s.copy()
        t[k] += shift
        nav = Navigator(NOISY, rate_hz=100.0)
        res = nav.run(t, walk.gyro_rad_s, walk.accel_m_s2)
        assert np.flatnonzero(~res.accepted).tolist() == [k]
        assert nav.rejections["time_outlier"] == 1 and nav.time_jumps == 0
        assert np.abs(res.position[-1] - clean.position[-1]).max() < 0.05


@pytest.mark.parametrize("cut", ["push", "queue", None, 0, 3, JUMP_CONFIRM_SAMPLES - 1])
def test_time_jumping_back_and_staying_back_reinitialises_the_navigation(cut):
    """A looped recording (the second walk's stamps start again from 0): one time jump, one
    re-initialisation, and no sample of the new line lost: the JUMP_CONFIRM_SAMPLES - 1
    samples held until the jump was confirmed start it, so the output from the jump on equals
    a fresh navigator's given the whole second walk; alike sample by sample (``push``), in
    the node's batches (``queue``), in one `run` (None) and in chunks cut anywhere in the
    confirming run (the held samples of an earlier chunk were returned rejected there)."""
    first = simulate_walk(8, rate_hz=100.0, noise=_noise(NOISY), seed=32)
    second = simulate_walk(8, rate_hz=100.0, noise=_noise(NOISY), seed=33)
    t = np.concatenate([first.t_s, second.t_s])
    g = np.concatenate([first.gyro_rad_s, second.gyro_rad_s])
    a = np.concatenate([first.accel_m_s2, second.accel_m_s2])
    n1 = first.t_s.size
    nav = Navigator(NOISY, rate_hz=100.0)
    if cut == "push":
        states = [nav.push(t[i], g[i], a[i]) for i in range(t.size)]
        accepted = np.array([s_.accepted for s_ in states])
        position = np.array([s_.position_m for s_ in states])
    elif cut == "queue":  # batches of 37 cut across the held samples: every sample a row
        parts = []
        for lo in range(0, t.size, 37):
            for i in range(lo, min(t.size, lo + 37)):
                nav.queue(t[i], g[i], a[i])
            parts.append(nav.navigate_queued())
        accepted = np.ones(t.size, dtype=bool)
        position = np.concatenate([r.position for r in parts])
    else:
        edges = (0, t.size) if cut is None else (0, n1 + cut, t.size)
        parts = [nav.run(t[lo:hi], g[lo:hi], a[lo:hi])
                 for lo, hi in zip(edges[:-1], edges[1:], strict=True)]
        accepted = np.concatenate([r.accepted for r in parts])
        position = np.concatenate([r.position for r in parts])
    assert position.shape == (t.size, 3)
    assert nav.time_jumps == 1 and nav.jump_resets == 1
    assert nav.gate.rejected == 0 and nav.gate.accepted == t.size
    held = {"push": JUMP_CONFIRM_SAMPLES - 1, "queue": 0, None: 0}.get(cut, cut)
    assert accepted[:n1].all() and not accepted[n1:n1 + held].any()
    assert accepted[n1 + held:].all()
    ref = Navigator(NOISY, rate_hz=100.0)
    fresh = ref.run(second.t_s, second.gyro_rad_s, second.accel_m_s2)
    new_line = accepted & (np.arange(t.size) >= n1)
    np.testing.assert_allclose(position[new_line], fresh.position[new_line[n1:]], atol=1e-9)
    np.testing.assert_allclose(nav.state().position_m, fresh.position[-1], atol=1e-9)
    assert nav._nav_start_t == ref._nav_start_t
    assert np.abs(fresh.position[-1]).max() > 1.0  # it walked, from the origin again

    refused = Navigator(NOISY.replace(**{"input.reset_on_time_jump": False}), rate_hz=100.0)
    res = refused.run(t, g, a)
    assert refused.time_jumps == 1 and refused.jump_resets == 0
    assert res.accepted[:n1].all() and not res.accepted[n1:].any()
    assert refused.rejections["time_outlier"] + refused.rejections["time_not_increasing"] == (
        second.t_s.size)
    np.testing.assert_array_equal(res.position[n1:], res.position[n1 - 1:n1].repeat(
        second.t_s.size, axis=0))


@pytest.mark.parametrize("cut", [None, 0, 3, JUMP_CONFIRM_SAMPLES - 1])
def test_a_forward_time_jump_is_a_gap_and_loses_no_sample(cut):
    """Stamps 5 s ahead from mid-walk on (and staying ahead): one time jump, one gap, no
    reset, and no sample lost: the JUMP_CONFIRM_SAMPLES - 1 samples held until the jump was
    confirmed are navigated then, before the confirming one, so the positions equal a
    navigator's given every sample with the true 5 s gap (`feed_admitted`, no gate); alike
    sample by sample (``cut`` None) and in chunks cut anywhere in the confirming run (the
    held samples of an earlier chunk were returned rejected there: navigated at the jump)."""
    walk = simulate_walk(12, rate_hz=100.0, noise=_noise(NOISY), seed=36)
    t = walk.t_s.copy()
    j = 600
    t[j:] += 5.0
    nav = Navigator(NOISY, rate_hz=100.0)
    if cut is None:
        states = [nav.push(t[i], walk.gyro_rad_s[i], walk.accel_m_s2[i]) for i in range(t.size)]
        accepted = np.array([s_.accepted for s_ in states])
        position = np.array([s_.position_m for s_ in states])
    else:
        edges = (0, j + cut, t.size)
        parts = [nav.run(t[a:b], walk.gyro_rad_s[a:b], walk.accel_m_s2[a:b])
                 for a, b in zip(edges[:-1], edges[1:], strict=True)]
        accepted = np.concatenate([r.accepted for r in parts])
        position = np.concatenate([r.position for r in parts])
    assert nav.time_jumps == 1 and nav.jump_resets == 0 and nav.gaps == 1
    assert sum(nav.rejections.values()) == 0 and nav.gate.accepted == t.size
    # each held sample's row says what was known then: not accepted (yet), the last state
    held = JUMP_CONFIRM_SAMPLES - 1 if cut is None else cut
    assert accepted[:j].all() and not accepted[j:j + held].any() and accepted[j + held:].all()
    assert nav.aligned and np.isfinite(nav.state().position_m).all()
    ref = Navigator(NOISY, rate_hz=100.0)
    want = []
    for i in range(t.size):
        ref.feed_admitted(t[i], walk.gyro_rad_s[i], walk.accel_m_s2[i])
        want.append(ref.state().position_m)
    assert ref.gaps == 1
    np.testing.assert_allclose(position[accepted], np.array(want)[accepted], atol=1e-9)
    np.testing.assert_allclose(nav.state().position_m, ref.state().position_m, atol=1e-9)
    assert np.abs(position[-1] - position[j - 1]).max() > 1.0  # it walked on


def test_queued_batches_navigate_the_samples_a_forward_jump_held():
    """The node's batch path (`queue` + `navigate_queued`) across a forward 5 s jump: the held
    samples are rows of the batch that confirms the jump, before the confirming sample, so
    every sample is a row and the positions equal a navigator's given every sample with the
    true 5 s gap (`feed_admitted`)."""
    walk = simulate_walk(12, rate_hz=100.0, noise=_noise(NOISY), seed=36)
    t = walk.t_s.copy()
    t[600:] += 5.0
    nav = Navigator(NOISY, rate_hz=100.0)
    parts = []
    for a in range(0, t.size, 37):  # batches cut across the held samples
        for i in range(a, min(t.size, a + 37)):
            nav.queue(t[i], walk.gyro_rad_s[i], walk.accel_m_s2[i])
        res = nav.navigate_queued()
        if res is not None:
            parts.append(res.position)
    position = np.concatenate(parts)
    assert nav.time_jumps == 1 and nav.gaps == 1 and sum(nav.rejections.values()) == 0
    assert position.shape[0] == t.size
    ref = Navigator(NOISY, rate_hz=100.0)
    want = []
    for i in range(t.size):
        ref.feed_admitted(t[i], walk.gyro_rad_s[i], walk.accel_m_s2[i])
        want.append(ref.state().position_m)
    np.testing.assert_allclose(position, np.array(want), atol=1e-9)


@pytest.mark.parametrize("chunks", [None, (1,), (5, 300)])
def test_a_bogus_first_header_stamp_moves_the_time_base_to_the_real_time_line(chunks):
    """Header stamps: one message stamped 1 ns, then the walk at epoch stamps. Once the real
    time line is confirmed the gate's epoch moves to its first sample; the navigation restarts
    there (with the samples held until the confirmation), so its times, its start and its
    output equal a navigator's given the whole walk (no anchoring at 1 ns: times of the order
    of the walk, not of 1.7e9 s); sample by sample (``chunks`` None) and in chunks."""
    walk = simulate_walk(12, rate_hz=100.0, noise=_noise(NOISY), seed=37)
    base = 1_700_000_000 * 10**9
    stamps = np.concatenate([[1], base + np.rint(walk.t_s * 1e9).astype(np.int64)])
    g = np.concatenate([walk.gyro_rad_s[:1], walk.gyro_rad_s])
    a = np.concatenate([walk.accel_m_s2[:1], walk.accel_m_s2])
    frames = np.full(stamps.size, "imu", dtype=object)
    k = JUMP_CONFIRM_SAMPLES  # the real line's 10th sample confirms it
    nav = Navigator(NOISY, rate_hz=100.0)
    if chunks is None:
        gate = nav.gate
        for i, s_ in enumerate(stamps.tolist()):
            assert gate.check_header(s_ // 10**9, s_ % 10**9, "imu") is None
            nav.feed(gate.time_s(s_), g[i], a[i])
        t_out = None
    else:
        edges = [0, *chunks, stamps.size]
        parts = []
        for lo, hi in zip(edges[:-1], edges[1:], strict=True):
            codes, t = nav.gate.check_headers(stamps[lo:hi], frames[lo:hi])
            parts.append(nav.run(t, g[lo:hi], a[lo:hi], header_codes=codes))
        t_out = np.concatenate([r.t_s for r in parts])
        np.testing.assert_array_equal(t_out[k:], (stamps[k:] - stamps[1]) / 1e9)
    assert nav.gate.epoch_ns == stamps[1]
    assert nav.time_jumps == 1 and nav.jump_resets == 0 and nav.gate.rejected == 0
    ref = Navigator(NOISY, rate_hz=100.0)
    ref.run((stamps[1:] - stamps[1]) / 1e9, g[1:], a[1:])
    state, want = nav.state(), ref.state()
    assert state.t_s == want.t_s == pytest.approx(walk.t_s[-1] - walk.t_s[0])
    np.testing.assert_allclose(state.position_m, want.position_m, atol=1e-9)
    assert nav._nav_start_t == ref._nav_start_t < 5.0


def test_a_first_stamp_an_hour_early_is_a_gap_and_the_walk_navigates():
    walk = simulate_walk(10, rate_hz=100.0, noise=_noise(NOISY), seed=34)
    t = walk.t_s.copy()
    t[0] -= 3600.0
    nav = Navigator(NOISY)  # the rate is inferred from these stamps
    res = nav.run(t, walk.gyro_rad_s, walk.accel_m_s2)
    assert nav.sample_rate_hz == pytest.approx(100.0)
    assert nav.time_jumps == 1 and nav.jump_resets == 0 and nav.gate.rejected == 0
    late = Navigator(NOISY, rate_hz=100.0).run(t[1:], walk.gyro_rad_s[1:],
                                               walk.accel_m_s2[1:])
    assert res.aligned[-1] and np.isfinite(res.sigma_par_analytic[-1])
    assert np.abs(res.position[-1] - late.position[-1]).max() < 0.05


def test_run_without_a_rate_refuses_a_first_chunk_without_one_before_consuming_it():
    walk = simulate_walk(4, rate_hz=100.0, seed=35)
    nav = Navigator(NOISY)
    for rows in (slice(0, 1), [0, 0, 0]):  # one sample; one stamp three times
        with pytest.raises(RateUnknownError, match="cannot infer the sample rate"):
            nav.run(walk.t_s[rows], walk.gyro_rad_s[rows], walk.accel_m_s2[rows])
        assert nav.gate.accepted == 0 and nav.gate.rejected == 0
    res = nav.run(walk.t_s, walk.gyro_rad_s, walk.accel_m_s2)
    assert res.accepted.all() and nav.sample_rate_hz == pytest.approx(100.0)
    # A chunk with nothing acceptable needs no rate: all rejected and counted.
    nav = Navigator(NOISY)
    res = nav.run(np.full(3, np.nan), np.zeros((3, 3)), np.zeros((3, 3)))
    assert not res.accepted.any() and nav.rejections["non_finite"] == 3


def test_a_clipped_jog_gives_the_same_numbers_pushed_run_and_in_chunks():
    """Clipped samples are held by `PeakRepair` on every path: a pushed sample's state (the last
    navigated one) is `run`'s row, also with a chunk boundary inside a clip."""
    w = simulate_walk(12, rate_hz=200.0, gait="jog", noise=GAIT_NOISE, seed=4,
                      gyro_range_rad_s=math.radians(800.0), mounting_rpy_rad=(0.05, -0.1, 0.0))
    nav = Navigator(NavConfig())
    whole = nav.run(w.t_s, w.gyro_rad_s, w.accel_m_s2)
    assert nav.repair.rebuilt > 5
    states = _push_all(Navigator(NavConfig(), rate_hz=res_rate(w)), w)
    assert np.abs(np.array([s.position_m for s in states]) - whole.position).max() < 1e-9
    assert np.abs(np.array([s.position_covariance for s in states])
                  - whole.position_covariance).max() < 1e-12
    assert np.array_equal(np.array([s.stance for s in states]), whole.stance)
    for name in ("sigma_par", "sigma_perp", "sigma_par_analytic", "sigma_perp_analytic"):
        b = np.array([getattr(s, name + "_m") for s in states])
        assert np.array_equal(np.isnan(whole.__dict__[name]), np.isnan(b)), name
        assert np.nanmax(np.abs(whole.__dict__[name] - b)) < 1e-9, name
    cut = int(np.flatnonzero(whole.clipped_gyro.any(axis=1))[-20]) + 1  # inside a clip
    chunked = Navigator(NavConfig())
    parts = [chunked.run(w.t_s[a:b], w.gyro_rad_s[a:b], w.accel_m_s2[a:b])
             for a, b in ((0, cut), (cut, len(w.t_s)))]
    assert np.abs(np.concatenate([p.position for p in parts]) - whole.position).max() < 1e-9


def test_default_covariance_holds_the_real_umn_walk_inside_3_sigma(data_dir):
    """A real walk (test/data: UMN right foot, 60 Hz, 120 s of laps with a turn every few
    metres; motion-capture foot position at 10 Hz, read east-north-up): with the default
    configuration, after the best rigid 2-D fit of the track onto the reference, at least 90 %
    of the reference points lie inside the filter's 3-sigma ellipse (Mahalanobis d <= 3), and
    the RMSE is below the recording authors' own EKF-ZUPT (mean error 1.31 m)."""
    from zupt_ros.io.bagio import read_imu_bag
    from zupt_ros.io.datasets import load_umn_mocap

    folder = data_dir / "umn-dual-foot-mocap"
    rec = read_imu_bag(folder / "imuMeasRight_bag")
    truth = load_umn_mocap(folder / "positionGtRight_10hz.csv", "right")
    t = rec.t_s - rec.t_s[0]
    res = Navigator(NavConfig(), rate_hz=rec.rate_hz).run(t, rec.gyro_rad_s, rec.accel_m_s2)
    idx = np.searchsorted(t, truth.t_s - 1e-6)
    ok = res.aligned[idx]
    assert ok.mean() > 0.95
    est = res.position[idx[ok]][:, [1, 0]]  # NED -> (east, north)
    cov = res.position_covariance[idx[ok]][:, [1, 0]][:, :, [1, 0]]
    ref = truth.position_m[ok, :2]
    # best rigid 2-D fit (Kabsch: rotation + translation, no scale, no reflection)
    a, b = est - est.mean(axis=0), ref - ref.mean(axis=0)
    u, _, vt = np.linalg.svd(a.T @ b)
    r = vt.T @ np.diag([1.0, np.sign(np.linalg.det(vt.T @ u.T))]) @ u.T
    err = est @ r.T + (ref.mean(axis=0) - r @ est.mean(axis=0)) - ref
    cov_fit = np.einsum("ij,njk,lk->nil", r, cov, r) + 1e-12 * np.eye(2)  # (1 um)^2: P0 = 0
    d = np.sqrt(np.einsum("ni,nij,nj->n", err, np.linalg.inv(cov_fit), err))
    assert np.mean(d <= 3.0) >= 0.90, (np.mean(d <= 3.0), np.median(d))
    assert np.sqrt(np.mean(np.sum(err**2, axis=1))) < 1.31


@pytest.mark.parametrize("correlation_s, rate_hz", [(0.0, 100.0), (0.0, 800.0), (0.02, 100.0),
                                                    (0.02, 800.0)])
def test_the_bound_counts_the_zupts_the_filter_applies(correlation_s, rate_hz):
    """Decimated ZUPTs (one per correlation time, `ZuptEkf.zero_velocity_update`) carry the
    information per stance of 1 / tau updates per second, so eq. (11)'s t_stance f is the
    number of updates made: the 9-state filter's along-track sigma stays at ~0.75 of the bound
    (eq. 11's known overestimate) at 100 and 800 Hz, with or without decimation (counting
    every sample at 800 Hz with tau = 0.02 s would put the bound 4 x too low)."""
    cfg = PAPER.replace(**{"zupt.sigma_mps": 0.05, "zupt.correlation_s": correlation_s,
                           "imu.gyro_arw_deg_rt_h": 0.2, "imu.accel_vrw_mg_rt_hz": 0.14})
    w = simulate_walk(60, rate_hz=rate_hz, noise=_noise(cfg), seed=1)
    nav = Navigator(cfg)
    res = nav.run(w.t_s, w.gyro_rad_s, w.accel_m_s2)
    assert 0.65 < res.sigma_par[-1] / res.sigma_par_analytic[-1] < 0.85
    every = max(1, round(correlation_s * rate_hz))
    k = nav._zupt_rate(nav._gait_tuple())
    stride, stance = nav._gait_tuple()[:2]
    assert k == pytest.approx((2 - stride / 4) * stride * 0.05**2 / (stance * rate_hz / every),
                              rel=1e-12)


@pytest.mark.parametrize("rate_hz", [100.0, 800.0])
def test_the_vrw_flag_is_raised_for_a_vrw_dominated_imu_not_the_default(rate_hz):
    """The VRW check is taken against the rate k the bound uses (`analytic.
    vrw_negligibility_ratio`): the default IMU (1 mg/sqrt(Hz), w = 0.05 m/s decimated, the
    stance-common velocity) is far from the flag at 100 and 800 Hz; 20 mg/sqrt(Hz) raises it."""
    w = simulate_walk(20, rate_hz=rate_hz, noise=GAIT_NOISE, seed=2)
    flags = {}
    for vrw_mg in (NavConfig().imu.accel_vrw_mg_rt_hz, 20.0):
        nav = Navigator(NavConfig().replace(**{"imu.accel_vrw_mg_rt_hz": vrw_mg}))
        nav.run(w.t_s, w.gyro_rad_s, w.accel_m_s2)
        flags[vrw_mg] = nav.analytic_validity()
    default, noisy = flags[NavConfig().imu.accel_vrw_mg_rt_hz], flags[20.0]
    assert default["vrw_ratio"] < 0.01 and not default["vrw_flag"]
    assert noisy["vrw_ratio"] > 0.1 and noisy["vrw_flag"]
    assert noisy["vrw_ratio"] == pytest.approx(400.0 * default["vrw_ratio"], rel=1e-9)
    assert not default["high_arw_flag"]


#: `filter.clip_touchdown_max_ms` -> the kernel's least share of these clipped runs' samples: a
#: clipped swing waits in Python until its footfall (`clip_repair`), and its released samples go
#: through the kernel again (`Navigator._step_released`), with the touchdown fit or without.
KERNEL_SHARE = {0.0: 0.5, 800.0: 0.5}


@pytest.mark.parametrize("touchdown_ms", sorted(KERNEL_SHARE))
def test_queued_batches_give_the_states_of_feeding_one_by_one(touchdown_ms):
    """`queue` + `navigate_queued` (the node's drained messages, navigated in one batch) give,
    row by row, the states `push` gives one sample at a time (1e-9), mixed with single `feed`s,
    through clipped samples held by `PeakRepair`, rejected samples, a gap and a backward time
    jump that restarts the navigation inside a batch (the samples held until it was confirmed
    are rows of that batch, before the confirming one)."""
    w = simulate_walk(12, rate_hz=200.0, gait="jog", noise=GAIT_NOISE, seed=4,
                      gyro_range_rad_s=math.radians(800.0), mounting_rpy_rad=(0.05, -0.1, 0.0))
    t, g, a = w.t_s.copy(), w.gyro_rad_s.copy(), w.accel_m_s2.copy()
    g[900] = np.nan  # rejected: non_finite
    t[1201] = t[1200]  # rejected: time_not_increasing
    t[1500:] += 0.3  # a gap (> input.max_gap_s): navigation pauses until the next rest
    back = 1800  # from here on the stamps start again at 0.5 s: a confirmed jump back
    t[back:] = t[back:] - t[back] + 0.5
    cfg = NavConfig().replace(**{"filter.clip_touchdown_max_ms": touchdown_ms})
    ref = Navigator(cfg, rate_hz=200.0)
    states = [ref.push(t[k], g[k], a[k]) for k in range(t.size)]
    nav = Navigator(cfg, rate_hz=200.0)
    rng = np.random.default_rng(0)
    rows, k, batches = [], 0, 0
    while k < t.size:
        size = int(rng.integers(1, 60))
        if size < 4:  # now and then single samples through `feed`
            for j in range(k, min(t.size, k + size)):
                if nav.feed(t[j], g[j], a[j]) is None:
                    rows.append((j, nav.state()))
        else:
            accepted = []  # the rows: the samples a jump held (None, returned rejected by
            # `push` in their time) and those accepted
            for j in range(k, min(t.size, k + size)):
                if nav.queue(t[j], g[j], a[j]) is None:
                    accepted += [None] * len(nav.gate.replayed) + [j]
            res = nav.navigate_queued()
            assert (res is None) == (not accepted) and (res is None or len(res) == len(accepted))
            rows += [(j, (res, r)) for r, j in enumerate(accepted) if j is not None]
            batches += 1
        k += size
    assert batches > 20 and nav.repair.rebuilt > 5 and nav.jump_resets == 1 and nav.gaps == 1
    assert nav.rejections == ref.rejections
    if kernel.BACKEND == "c":  # the batches ran in the kernel (since the restart, which
        # restarts the count), the clipped stretches in Python; none with ZUPT_ROS_KERNEL=python
        assert nav.kernel_samples > KERNEL_SHARE[touchdown_ms] * (t.size - back)
    else:
        assert nav.kernel_samples == 0
    assert nav.navigate_queued() is None
    assert [j for j, _ in rows] == [k for k, s in enumerate(states) if s.accepted]
    for j, got in rows:
        want = states[j]
        if isinstance(got, tuple):
            res, r = got
            pos, cov, q = res.position[r], res.covariance[r], res.attitude[r]
            vel, bias = res.velocity[r], res.gyro_bias[r]
            aligned, stance = res.aligned[r], res.stance[r]
            sig = (res.sigma_par[r], res.sigma_perp[r], res.sigma_par_analytic[r],
                   res.sigma_perp_analytic[r])
            direction = res.walking_direction_ne[r]
        else:
            pos, cov, q, vel, bias = (got.position_m, got.covariance, got.attitude_q,
                                      got.velocity_mps, got.gyro_bias_rad_s)
            aligned, stance, direction = got.aligned, got.stance, got.walking_direction_ne
            sig = (got.sigma_par_m, got.sigma_perp_m, got.sigma_par_analytic_m,
                   got.sigma_perp_analytic_m)
        assert (aligned, stance) == (want.aligned, want.stance), j
        np.testing.assert_allclose(pos, want.position_m, rtol=0, atol=1e-9)
        np.testing.assert_allclose(vel, want.velocity_mps, rtol=0, atol=1e-9)
        np.testing.assert_allclose(q, want.attitude_q, rtol=0, atol=1e-9)
        np.testing.assert_allclose(bias, want.gyro_bias_rad_s, rtol=0, atol=1e-9)
        np.testing.assert_allclose(cov, want.covariance, rtol=0, atol=1e-12)
        np.testing.assert_allclose(direction, want.walking_direction_ne, rtol=0, atol=1e-9)
        np.testing.assert_allclose(sig, (want.sigma_par_m, want.sigma_perp_m,
                                         want.sigma_par_analytic_m, want.sigma_perp_analytic_m),
                                   rtol=0, atol=1e-9)


def _with_swing_dips(w, samples=3):
    """The true stance plus, in every swing, ``samples`` stance samples at the instant the body
    vertical is farthest from the stance before it (a quiet instant a detector can take for a
    footfall), and the angles there (deg)."""
    down = w.attitude_dcm[:, 2, :]  # C_bn^T e_down: row 3 of C_bn
    st = w.stance.copy()
    edges = np.flatnonzero(np.diff(w.stance.astype(int)))
    angles = []
    for end, start in zip(edges[::2], edges[1::2], strict=False):
        if w.stance[end + 1]:
            continue  # a swing runs from a stance's end + 1 to the next stance
        ref = down[end]
        cos = np.clip(down[end + 1:start + 1] @ ref, -1.0, 1.0)
        k = end + 1 + int(np.argmin(cos))
        st[k:k + samples] = True
        angles.append(math.degrees(math.acos(cos.min())))
    return st, np.array(angles)


def test_a_stance_tilted_from_the_last_footfall_gets_no_zupt():
    """zupt.max_tilt_change_deg: stance samples in the middle of a run's swings (the foot
    pitched 60 deg, moving at metres per second; shorter than the footfalls) get no ZUPT; the
    navigation is then exactly the one with the true stance. With the test off they are ZUPTed
    and the run ends far off."""
    w = simulate_walk(n_strides=30, rate_hz=200.0, gait="run", noise=GAIT_NOISE, seed=3)
    dips, angles = _with_swing_dips(w)
    assert angles.size >= 29 and angles.min() > 50.0
    cfg = NavConfig()
    assert cfg.zupt.max_tilt_change_deg == 45.0
    true_nav, nav = Navigator(cfg, rate_hz=w.rate_hz), Navigator(cfg, rate_hz=w.rate_hz)
    want = true_nav.run(w.t_s, w.gyro_rad_s, w.accel_m_s2, stance=w.stance)
    got = nav.run(w.t_s, w.gyro_rad_s, w.accel_m_s2, stance=dips)
    assert true_nav.tilt_rejections == 0
    assert nav.tilt_rejections == 3 * angles.size
    np.testing.assert_array_equal(got.position, want.position)
    np.testing.assert_array_equal(got.position_covariance, want.position_covariance)
    off = Navigator(cfg.replace(**{"zupt.max_tilt_change_deg": 0.0}), rate_hz=w.rate_hz)
    bad = off.run(w.t_s, w.gyro_rad_s, w.accel_m_s2, stance=dips)
    assert off.tilt_rejections == 0
    err_good = np.hypot(*(want.position[-1, :2] - w.position_m[-1, :2]))
    err_bad = np.hypot(*(bad.position[-1, :2] - w.position_m[-1, :2]))
    assert err_good < 0.005 * w.distance_m() < 0.5 * err_bad


def test_the_tilt_reference_expires_and_a_longer_stance_replaces_it():
    """The last ZUPT's vertical is the reference for zupt.tilt_reference_max_s only: with two
    footfalls missed (1.8 s without a ZUPT) a swing dip is ZUPTed; with a reference kept for
    100 s it is not. A reference so set by a one-sample dip is replaced by the next footfall
    as soon as that has lasted longer (one sample refused), so a wrong reference cannot lock
    the ZUPTs out."""
    w = simulate_walk(n_strides=20, rate_hz=200.0, gait="run", noise=GAIT_NOISE, seed=4)
    dips, _ = _with_swing_dips(w, samples=1)
    onsets = np.flatnonzero(np.diff(w.stance.astype(int)) == 1) + 1
    a, b = onsets[10], onsets[12]  # strides 10 and 11: their stances missed
    mask = w.stance.copy()
    mask[a:b] = False
    dip = a + np.flatnonzero(dips[a:b] & ~w.stance[a:b])[-1]
    last_zupt = np.flatnonzero(mask[:a])[-1]
    assert w.t_s[dip] - w.t_s[last_zupt] > 1.0
    mask[dip] = True
    end = dip + 1
    for keep_s, rejected in ((NavConfig().zupt.tilt_reference_max_s, 0), (100.0, 1)):
        nav = Navigator(NavConfig().replace(**{"zupt.tilt_reference_max_s": keep_s}),
                        rate_hz=w.rate_hz)
        nav.run(w.t_s[:end], w.gyro_rad_s[:end], w.accel_m_s2[:end], stance=mask[:end])
        assert nav.tilt_rejections == rejected, keep_s
    # dips in every swing: all refused but those of the two swings without a footfall (the
    # first after the expiry, the second matching it), and one sample of the footfall after
    # them; the run ends far closer than with every dip ZUPTed
    mask |= dips
    mask[a:b] &= ~w.stance[a:b]
    n_dips, n_missed = int((mask & ~w.stance).sum()), int(mask[a:b].sum())
    assert n_missed == 2
    errs = []
    for tilt_deg, rejected in ((45.0, n_dips - n_missed + 1), (0.0, 0)):
        nav = Navigator(NavConfig().replace(**{"zupt.max_tilt_change_deg": tilt_deg}),
                        rate_hz=w.rate_hz)
        res = nav.run(w.t_s, w.gyro_rad_s, w.accel_m_s2, stance=mask)
        assert nav.tilt_rejections == rejected
        errs.append(np.hypot(*(res.position[-1, :2] - w.position_m[-1, :2])))
    assert errs[0] < 0.2 * errs[1]
