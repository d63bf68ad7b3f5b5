"""gait: stride period, stance duration, stride length, speed and direction from detections."""

import math
import statistics

import numpy as np
import pytest

from zupt_ros.core.gait import GaitEstimator, median
from zupt_ros.core.sim import GaitSpec, simulate_walk


def _feed(est, walk, stance=None):
    stance = walk.stance if stance is None else stance
    for t, s, p in zip(walk.t_s, stance, walk.position_m, strict=True):
        est.update(float(t), bool(s), float(p[0]), float(p[1]))


def test_the_median_is_that_of_the_statistics_module_bit_for_bit():
    rng = np.random.default_rng(0)
    for size in range(1, 10):
        for _ in range(200):
            values = (rng.uniform(0.0, 2.0, size) * rng.choice([1.0, 1e-9, 1e6])).tolist()
            assert median(values) == statistics.median(values)
    with pytest.raises(IndexError):
        median([])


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


def _state(est):
    return {k: (list(v) if hasattr(v, "maxlen") else v) for k, v in vars(est).items()}


@pytest.mark.parametrize("flicker", [False, True])
def test_update_run_leaves_the_state_of_updating_sample_by_sample(flicker):
    """`update_run` over arrays, in pieces, ends in exactly the state of `update` on each
    sample, and yields (right after its `update`) every sample at which a footfall or a new
    estimate happened: the ones `Navigator` acts on."""
    walk = simulate_walk(n_strides=12, rate_hz=100.0, path="loop")
    stance = walk.stance.copy()
    if flicker:  # short swings inside stances and single-sample stances in swings
        rng = np.random.default_rng(3)
        flips = rng.choice(len(stance), size=len(stance) // 20, replace=False)
        stance[flips] = ~stance[flips]
    one = GaitEstimator()
    events = []
    for k, (t, s, p) in enumerate(zip(walk.t_s, stance, walk.position_m, strict=True)):
        before = (one.version, one.footfalls)
        one.update(float(t), bool(s), float(p[0]), float(p[1]))
        if (one.version, one.footfalls) != before:
            events.append((k, one.version, one.footfalls, one.direction_ne))
    run = GaitEstimator()
    seen = []
    for a, b in ((0, 7), (7, 300), (300, 301), (301, len(stance))):
        for j in run.update_run(walk.t_s[a:b], stance[a:b], walk.position_m[a:b, 0],
                                walk.position_m[a:b, 1]):
            seen.append((a + j, run.version, run.footfalls, run.direction_ne))
    assert _state(run) == _state(one)
    moments = {k: rest for k, *rest in seen}
    for k, *rest in events:
        assert moments.get(k) == rest, k
    assert len(events) >= 20
    assert len(seen) < len(stance) / 4  # `update` itself only where it does more than count
