"""Specification of `zupt_ros.core.path_bound`: the path-aware form of eqs. (11)/(12).

- On a straight walk it is eqs. (11)/(12) (`zupt_ros.core.analytic`), to 1e-9, in any direction
  and with an initial heading sigma.
- The vectorised (batch) evaluation equals the streaming one.
- Its per-footfall table is a view that later footfalls do not change, stored as one float64 row
  per footfall (no per-footfall Python objects: a node walking for hours keeps flat memory).
- The gyro-bias extension adds (b v t^2 / 2)^2 across a straight walk.
- On simulated loops and figure-eights it matches the covariance of the 9-state paper-model
  filter (the paper's noise: VRW 0.14 mg/sqrt(Hz), w = 0.01 m/s, 100 Hz; ARW 2 deg/sqrt(h))
  within 15 % along and across once the heading term dominates (the second half of the walk),
  over 10 seeds, where the straight-walk formula is off by a factor of several.
"""

import math

import numpy as np
import pytest

from zupt_ros.core import analytic as an
from zupt_ros.core.config import NavConfig
from zupt_ros.core.path_bound import PathBound
from zupt_ros.core.pipeline import Navigator
from zupt_ros.core.sim import GaitSpec, ImuNoise, simulate_walk
from zupt_ros.core.units import (
    arw_deg_per_sqrt_h_to_rad_per_sqrt_s,
    vrw_mg_per_sqrt_hz_to_m_s_per_sqrt_s,
)

T_STRIDE, T_STANCE, STRIDE_M, RATE, W = 1.12, 0.44, 1.4, 100.0, 0.01
SPEED = STRIDE_M / T_STRIDE
ARW_DEG = 2.0
ARW = arw_deg_per_sqrt_h_to_rad_per_sqrt_s(ARW_DEG)
VRW_MG = 0.14
K = an.along_track_variance_rate_m2_per_s(T_STRIDE, T_STANCE, RATE, W)


def straight_bound(heading_rad, psi0, n_strides=60, start=(3.0, -2.0), t0=5.0):
    """PathBound over a constant-speed straight walk; (t rel, par, perp) at footfalls and at
    mid-stride points (position on the segment)."""
    u = np.array([math.cos(heading_rad), math.sin(heading_rad)])
    pb = PathBound()
    pb.start(t0, *start)
    out = []
    for i in range(1, n_strides + 1):
        for frac in (0.37, 1.0):
            t = (i - 1 + frac) * T_STRIDE
            p = np.array(start) + SPEED * t * u
            if frac == 1.0:
                pb.add_footfall(t0 + t, *p)
            out.append((t, *pb.sigmas(t0 + t, *p, *u, K, ARW, psi0)))
    return np.array(out)


@pytest.mark.parametrize("heading_deg", [0.0, 37.0, -120.0])
@pytest.mark.parametrize("psi0_deg", [0.0, 1.5])
def test_straight_walk_is_eqs_11_12(heading_deg, psi0_deg):
    psi0 = math.radians(psi0_deg)
    rows = straight_bound(math.radians(heading_deg), psi0)
    t = rows[:, 0]
    np.testing.assert_allclose(rows[:, 1], an.sigma_parallel_m(t, T_STRIDE, T_STANCE, RATE, W),
                               rtol=1e-9)
    np.testing.assert_allclose(
        rows[:, 2], an.sigma_perpendicular_m(t, T_STRIDE, T_STANCE, RATE, W, ARW, SPEED, psi0),
        rtol=1e-9)


def test_before_start_the_bound_is_unknown_and_footfalls_are_ignored():
    pb = PathBound()
    pb.add_footfall(1.0, 1.0, 1.0)
    assert pb.footfalls == 0
    assert all(math.isnan(x) for x in pb.sigmas(2.0, 1.0, 1.0, 1.0, 0.0, K, ARW))


def test_batch_equals_streaming_on_a_turning_path():
    rng = np.random.default_rng(3)
    pb = PathBound()
    pb.start(0.0, 0.0, 0.0)
    t, p, streamed, counts, samples = 0.0, np.zeros(2), [], [], []
    for _ in range(40):
        for _ in range(5):
            t += 0.2
            p = p + rng.normal(0.0, 0.3, 2)
            samples.append((t, *p))
            counts.append(pb.footfalls)
            streamed.append(pb.moment(t, *p)[0])
        pb.add_footfall(t, *p)
    s = np.array(samples)
    (m2, m1), _ = pb.moment_batch(s[:, 0], s[:, 1], s[:, 2], counts)
    np.testing.assert_allclose(np.stack(m2, axis=1), np.array([x[0] for x in streamed]),
                               rtol=1e-12)
    np.testing.assert_allclose(np.stack(m1, axis=1), np.array([x[1] for x in streamed]),
                               rtol=1e-12)


def test_the_table_is_a_stable_read_only_view_of_one_float_row_per_footfall():
    pb = PathBound()
    assert pb.table().shape == (0, 8)
    pb.start(10.0, 1.0, 2.0)
    rng = np.random.default_rng(5)
    t, tables = 10.0, []
    for k in range(300):  # past several doublings of the buffer
        t += 1.0
        pb.add_footfall(t, *rng.normal(0.0, 5.0, 2))
        if k in (0, 63, 64, 200):
            tables.append((k, pb.table().copy(), pb.table()))
    final = pb.table()
    assert final.shape == (301, 8) and final.dtype == np.float64
    for k, copied, view in tables:
        assert view.shape == (k + 2, 8)
        np.testing.assert_array_equal(view, copied)  # unchanged by the footfalls after it
        np.testing.assert_array_equal(final[:k + 2], copied)
        assert not view.flags.writeable
    np.testing.assert_array_equal(final[0], np.zeros(8))  # the start
    assert final[-1, 0] == pytest.approx(300.0)  # times relative to the start
    assert pb._buf.nbytes <= 2 * 8 * 8 * 301  # the buffer: at most twice the rows, 8 floats


def test_gyro_bias_extension_on_a_straight_walk():
    """A constant vertical gyro bias of sigma b adds (b v t^2 / 2)^2 across, nothing along."""
    b = math.radians(100.0 / 3600.0)
    pb = PathBound()
    pb.start(0.0, 0.0, 0.0)
    for i in range(1, 41):
        t = i * T_STRIDE
        pb.add_footfall(t, SPEED * t, 0.0)
        base = pb.sigmas(t, SPEED * t, 0.0, 1.0, 0.0, K, ARW)
        par, perp = pb.sigmas(t, SPEED * t, 0.0, 1.0, 0.0, K, ARW, gyro_bias_sigma_rad_s=b)
        assert par == pytest.approx(base[0], rel=1e-12)
        assert perp**2 == pytest.approx(base[1] ** 2 + (b * SPEED * t * t / 2.0) ** 2,
                                        rel=1e-9)


def paper_config():
    return NavConfig.from_flat({
        "imu.gyro_arw_deg_rt_h": ARW_DEG, "imu.accel_vrw_mg_rt_hz": VRW_MG, "zupt.sigma_mps": W,
        "filter.states": 9, "alignment.initial_heading_sigma_deg": 0.0,
        "zupt.correlation_s": 0.0, "filter.gyro_scale_sigma": 0.0})


def ratios_over_walk(path, seed):
    """Navigator (9 states, paper noise, true stance) on a simulated walk: at the end of every
    stance in the second half, bound / filter sigma along and across, and eq. (11)/(12) /
    filter sigma."""
    gait = GaitSpec(stride_period_s=T_STRIDE, stance_s=T_STANCE, stride_length_m=STRIDE_M)
    noise = ImuNoise(arw_rad_per_sqrt_s=ARW,
                     vrw_m_s_per_sqrt_s=vrw_mg_per_sqrt_hz_to_m_s_per_sqrt_s(VRW_MG))
    walk = simulate_walk(n_strides=80, rate_hz=RATE, gait=gait, path=path, noise=noise,
                         seed=seed)
    res = Navigator(paper_config(), rate_hz=RATE).run(walk.t_s, walk.gyro_rad_s,
                                                      walk.accel_m_s2, stance=walk.stance)
    st = res.stance
    ends = np.flatnonzero(st[:-1] & ~st[1:])
    ends = ends[walk.t_s[ends] > walk.t_s[-1] / 2]
    t_nav = walk.t_s[ends] - walk.t_s[np.argmax(res.aligned)]
    eq11 = an.sigma_parallel_m(t_nav, T_STRIDE, T_STANCE, RATE, W)
    eq12 = an.sigma_perpendicular_m(t_nav, T_STRIDE, T_STANCE, RATE, W, ARW, SPEED)
    return (res.sigma_par_analytic[ends] / res.sigma_par[ends],
            res.sigma_perp_analytic[ends] / res.sigma_perp[ends],
            eq11 / res.sigma_par[ends], eq12 / res.sigma_perp[ends])


@pytest.mark.parametrize("path", ["loop", "figure8"])
def test_matches_the_paper_model_filter_on_turning_paths(path):
    worst_straight = 1.0
    for seed in range(10):
        par, perp, eq11, eq12 = ratios_over_walk(path, seed)
        assert par.size > 30
        assert np.all(np.abs(par - 1.0) < 0.15), (seed, par.min(), par.max())
        assert np.all(np.abs(perp - 1.0) < 0.15), (seed, perp.min(), perp.max())
        worst_straight = max(worst_straight, eq11.max(), 1.0 / eq11.min(), eq12.max(),
                             1.0 / eq12.min())
    # where the straight-walk formula is off by a factor of several
    assert worst_straight > 3.0
