"""Long runs with the default filter.

- A one-hour, 800 Hz run (2.9 M samples) fed in one-minute chunks, as the bag tool does with long
  bags: the covariance stays symmetric PSD and finite, memory stays bounded.
- 30-minute loops at 100 Hz, 20 seeds, IMU noise equal to the configuration's datasheet values,
  navigated end to end with the default configuration (default detector, no true stance):
  the final horizontal error lies inside the 3-sigma ellipse in >= 90 % of the seeds, and the
  heading sigma never decreases from one stance to the next (heading is unobservable with
  ZUPTs; the standard EKF fails both). The 2-hour figure: bench/consistency_long_walks.py.
- with a constant gyro scale-factor / misalignment matrix M (entries N(0, s^2), s the
  configured `filter.gyro_scale_sigma`, a datasheet's 1 %), 3-minute walking loops (one full
  turn, where the scale error's heading error s * 2 pi is largest against the ARW's) stay inside
  3 sigma in >= 90 % of 20 seeds: the heading noise follows the net turn (`ekf`).
- a gyro bias drawn from the filter's own prior (600 deg/h per axis, a consumer MEMS gyro before
  calibration), 10-minute loops: heading sigma about 50 deg at the end, heading errors of tens of
  degrees at a few hundred metres from the start; the final error is inside 3 sigma in >= 90 %
  of 20 seeds, because the position covariance follows the exact rotation of the heading error,
  not its first order (`ekf.heading_position_moment`; first order: 50 %).
"""

import math
import resource
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from zupt_ros import NavConfig, Navigator
from zupt_ros.core.sim import ImuNoise, simulate_walk


def _loop_30_min(seed: int):
    """(Mahalanobis distance of the final horizontal error, largest relative drop of the heading
    sigma between consecutive stance ends) for one seeded loop."""
    cfg = NavConfig()
    walk = simulate_walk(30 * 60.0, rate_hz=100.0, path="loop", seed=seed,
                         noise=ImuNoise(cfg.imu.arw_rad_per_sqrt_s, cfg.imu.vrw_m_s_per_sqrt_s))
    res = Navigator(cfg).run(walk.t_s, walk.gyro_rad_s, walk.accel_m_s2)
    e = res.position[-1, :2] - walk.position_m[-1, :2]
    d = math.sqrt(float(e @ np.linalg.solve(res.position_covariance[-1, :2, :2], e)))
    sig = np.sqrt(res.attitude_covariance[:, 2, 2])
    ends = np.flatnonzero(res.stance[:-1] & ~res.stance[1:] & res.aligned[:-1])
    drop = float(np.max((sig[ends[:-1]] - sig[ends[1:]]) / sig[ends[1:]]))
    return d, drop, len(ends)


def test_30_minute_loops_stay_inside_3_sigma_and_heading_sigma_never_shrinks():
    with ProcessPoolExecutor(2) as pool:
        out = list(pool.map(_loop_30_min, range(20)))
    d = np.array([o[0] for o in out])
    assert np.mean(d <= 3.0) >= 0.9, d
    assert all(o[2] > 1000 for o in out)  # stance ends of a 30-min walk
    assert max(o[1] for o in out) <= 1e-12, [o[1] for o in out]


def _loop_with_scale_error(seed: int) -> float:
    """Mahalanobis distance of the final horizontal error of a 3-min walking loop whose gyro
    reads (I + M) w, M constant with entries N(0, s^2)."""
    cfg = NavConfig()
    m = np.random.default_rng(1000 + seed).normal(0.0, cfg.filter.gyro_scale_sigma, 9)
    noise = ImuNoise(cfg.imu.arw_rad_per_sqrt_s, cfg.imu.vrw_m_s_per_sqrt_s,
                     gyro_scale_misalignment=tuple(m))
    walk = simulate_walk(3 * 60.0, rate_hz=100.0, path="loop", seed=seed, noise=noise,
                         gait="walk")
    res = Navigator(cfg).run(walk.t_s, walk.gyro_rad_s, walk.accel_m_s2)
    e = res.position[-1, :2] - walk.position_m[-1, :2]
    return math.sqrt(float(e @ np.linalg.solve(res.position_covariance[-1, :2, :2], e)))


def test_loops_with_a_datasheet_gyro_scale_error_stay_inside_3_sigma():
    with ProcessPoolExecutor(2) as pool:
        d = np.array(list(pool.map(_loop_with_scale_error, range(20))))
    assert np.mean(d <= 3.0) >= 0.9, d


def _loop_with_prior_gyro_bias(seed: int) -> float:
    """Mahalanobis distance of the final horizontal error of a 10-min loop whose gyro bias
    (sensor frame, constant) is drawn from the configured prior, 600 deg/h per axis."""
    cfg = NavConfig().replace(**{"imu.gyro_bias_sigma_deg_h": 600.0})
    bias = np.random.default_rng(500 + seed).normal(0.0, cfg.imu.gyro_bias_sigma_rad_s, 3)
    noise = ImuNoise(cfg.imu.arw_rad_per_sqrt_s, cfg.imu.vrw_m_s_per_sqrt_s,
                     gyro_bias_rad_s=tuple(bias))
    walk = simulate_walk(10 * 60.0, rate_hz=100.0, path="loop", seed=seed, noise=noise)
    res = Navigator(cfg).run(walk.t_s, walk.gyro_rad_s, walk.accel_m_s2)
    e = res.position[-1, :2] - walk.position_m[-1, :2]
    return math.sqrt(float(e @ np.linalg.solve(res.position_covariance[-1, :2, :2], e)))


def test_loops_with_a_gyro_bias_from_the_prior_stay_inside_3_sigma():
    with ProcessPoolExecutor(2) as pool:
        d = np.array(list(pool.map(_loop_with_prior_gyro_bias, range(20))))
    assert np.mean(d <= 3.0) >= 0.9, d


def test_one_hour_at_800_hz_keeps_a_proper_covariance_in_bounded_memory():
    cfg = NavConfig()
    noise = ImuNoise(cfg.imu.arw_rad_per_sqrt_s, cfg.imu.vrw_m_s_per_sqrt_s)
    nav = Navigator(cfg)
    t_offset = 0.0
    samples = 0
    rss_after_warmup = None
    for minute in range(60):
        walk = simulate_walk(55.0, rate_hz=800.0, noise=noise, seed=minute, path="loop")
        t = walk.t_s + t_offset
        t_offset = t[-1] + 1.0 / 800.0
        res = nav.run(t, walk.gyro_rad_s, walk.accel_m_s2)
        samples += len(t)
        cov = nav.ekf.cov
        assert np.isfinite(cov).all() and np.isfinite(res.position).all()
        assert np.abs(cov - cov.T).max() <= 1e-12 * np.abs(cov).max()
        assert np.linalg.eigvalsh(cov).min() >= -1e-12 * np.abs(cov).max()
        assert np.all(np.linalg.eigvalsh(res.position_covariance[::997]) > -1e-12)
        del res, walk
        if minute == 4:
            rss_after_warmup = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
            heading_var_at_5_min = nav.ekf.cov[2, 2]
    assert samples >= 2.8e6
    assert nav.aligned and nav.gaps == 0
    grown_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss_after_warmup
    assert grown_kib < 100 * 1024, f"peak memory grew by {grown_kib / 1024:.0f} MiB"
    # heading is unobservable, so its variance keeps growing (ARW, the vertical gyro bias
    # prior), as does the cross-track uncertainty; it stays finite
    assert heading_var_at_5_min < nav.ekf.cov[2, 2] < math.inf
