"""A one-hour, 800 Hz run (2.9 M samples): covariance stays symmetric PSD, finite, memory bounded.

The recording is fed to one Navigator in one-minute chunks, as the bag tool does with long bags.
"""

import resource

import numpy as np

from zupt_ros import NavConfig, Navigator
from zupt_ros.core.sim import ImuNoise, simulate_walk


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
    assert samples >= 2.8e6
    assert nav.aligned and nav.gaps == 0
    grown_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss_after_warmup
    assert grown_kib < 100 * 1024, f"peak memory grew by {grown_kib / 1024:.0f} MiB"
    # heading is unobservable, so cross-track uncertainty keeps growing, but it stays finite
    assert 0.0 < nav.ekf.cov[2, 2] < 1.0
