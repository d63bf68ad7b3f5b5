"""gait: stride period, stance duration, stride length, speed and direction from detections."""

import math

import numpy as np
import pytest

from zupt_ros.core.gait import GaitEstimator
from zupt_ros.core.sim import GaitSpec, simulate_walk


def _feed(est, walk, stance=None):
    stance = walk.stance if stance is None else stance
    for t, s, p in zip(walk.t_s, stance, walk.position_m, strict=True):
        est.update(float(t), bool(s), float(p[0]), float(p[1]))


def test_estimates_match_the_simulated_gait():
    gait = GaitSpec(stride_period_s=1.2, stance_s=0.5, stride_length_m=1.3)
    walk = simulate_walk(n_strides=10, rate_hz=200.0, gait=gait)
    est = GaitEstimator()
    assert math.isnan(est.stride_period_s) and not est.ready
    _feed(est, walk)
    assert est.ready
    assert est.stride_period_s == pytest.approx(1.2, abs=1 / 200)
    assert est.stance_s == pytest.approx(0.5, abs=2 / 200)
    assert est.stride_length_m == pytest.approx(1.3, abs=1e-9)
    assert est.mean_speed_mps == pytest.approx(1.3 / 1.2, rel=0.01)
    assert est.strides == 10
    assert est.distance_m == pytest.approx(13.0, abs=1e-6)
    assert est.direction_ne == pytest.approx((1.0, 0.0))


def test_direction_follows_the_last_stride():
    walk = simulate_walk(n_strides=6, rate_hz=100.0, heading_rad=math.pi / 2)
    est = GaitEstimator()
    _feed(est, walk)
    assert est.direction_ne == pytest.approx((0.0, 1.0), abs=1e-9)


def test_one_split_stance_does_not_move_the_median():
    walk = simulate_walk(n_strides=12, rate_hz=100.0)
    stance = walk.stance.copy()
    onsets = np.flatnonzero(np.diff(stance.astype(int)) == 1) + 1
    stance[onsets[5] + 20] = False  # one spurious break inside a stance
    est = GaitEstimator()
    _feed(est, walk, stance)
    assert est.stride_period_s == pytest.approx(1.1, abs=0.011)
    assert est.stride_length_m == pytest.approx(1.4, abs=1e-6)


def test_a_flicker_inside_a_stance_is_one_stance():
    walk = simulate_walk(n_strides=10, rate_hz=100.0)
    stance = walk.stance.copy()
    onsets = np.flatnonzero(np.diff(stance.astype(int)) == 1) + 1
    for k in onsets[1:]:
        stance[k + 10:k + 13] = False  # a 30 ms flicker in every stance
    est = GaitEstimator()
    _feed(est, walk, stance)
    assert est.stance_s == pytest.approx(0.55, abs=0.02)
    assert est.stride_period_s == pytest.approx(1.1, abs=0.011)
