"""Specification of `zupt_ros.core.monitor`, the ROS-free downstream covariance monitor:
pairing by exact stamp (any arrival order, bounded cache), sigmas along / across the walking
direction, ratios, levels with hysteresis and a minimum duration, staleness, bad inputs counted.
"""

import math

import numpy as np
import pytest

from zupt_ros.core.monitor import (
    ERROR,
    OK,
    WARN,
    CovarianceMonitor,
    MonitorConfig,
    directional_sigmas_m,
    monitor_columns,
)

NS = 1_000_000_000
U = (math.cos(math.radians(30.0)), math.sin(math.radians(30.0)))  # ENU walking direction


def cov_of(sig_par, sig_perp, u=U):
    """Horizontal covariance (xx, xy, yy) with sigmas sig_par along u, sig_perp across."""
    r = np.array([[u[0], -u[1]], [u[1], u[0]]])
    c = r @ np.diag([sig_par**2, sig_perp**2]) @ r.T
    return c[0, 0], c[0, 1], c[1, 1]


def feed(mon, stamp_ns, pose_sigmas, bound_sigmas, order=("pose", "bound", "direction"),
         clock_s=None):
    out = None
    for kind in order:
        if kind == "pose":
            r = mon.add_pose(stamp_ns, *cov_of(*pose_sigmas), clock_s=clock_s)
        elif kind == "bound":
            r = mon.add_bound(stamp_ns, *cov_of(*bound_sigmas), clock_s=clock_s)
        else:
            r = mon.add_direction(stamp_ns, 2.0 * U[0], 2.0 * U[1], clock_s=clock_s)
        out = r if r is not None else out
    return out


@pytest.mark.parametrize("order", [("pose", "bound", "direction"),
                                   ("bound", "direction", "pose"),
                                   ("direction", "pose", "bound")])
def test_pairs_by_exact_stamp_in_any_order_with_sigmas_along_and_across(order):
    mon = CovarianceMonitor()
    v = feed(mon, 5 * NS + 7, (0.2, 0.5), (0.4, 0.25), order)
    assert v["sigma_parallel_m"] == pytest.approx(0.2)
    assert v["sigma_perpendicular_m"] == pytest.approx(0.5)
    assert v["bound_parallel_m"] == pytest.approx(0.4)
    assert v["bound_perpendicular_m"] == pytest.approx(0.25)
    assert v["ratio_parallel"] == pytest.approx(0.5)
    assert v["ratio_perpendicular"] == pytest.approx(2.0)
    assert v["bound_valid"] is True
    assert mon.pairs == 1


def test_different_stamps_do_not_pair_and_the_cache_is_bounded():
    mon = CovarianceMonitor(MonitorConfig(cache_size=10))
    for k in range(25):
        assert mon.add_pose(k, *cov_of(0.1, 0.1)) is None
        assert mon.add_bound(k + 1000, *cov_of(0.1, 0.1)) is None
    assert mon.pairs == 0
    assert len(mon._cache) == 10 and mon.dropped_unpaired == 40
    assert "no pose/bound/direction with a common stamp" in mon.status().message


def test_directional_sigmas_north_and_east():
    par, perp = directional_sigmas_m(4.0, 0.0, 1.0, 1.0, 0.0)  # along x
    assert (par, perp) == (2.0, 1.0)
    par, perp = directional_sigmas_m(4.0, 0.0, 1.0, 0.0, 1.0)  # along y
    assert (par, perp) == (1.0, 2.0)


def run_ratio(mon, ratio_of_t, t0_s, t1_s, dt_s=0.1):
    """Pairs every dt_s with the filter sigma = ratio x bound on both axes; (t, level) list."""
    out = []
    for t in np.arange(t0_s, t1_s, dt_s):
        r = ratio_of_t(t)
        feed(mon, int(round(t * NS)), (0.3 * r, 0.6 * r), (0.3, 0.6))
        out.append((t, mon.level))
    return out


def test_shrunk_covariance_raises_warn_then_error_after_the_minimum_duration():
    cfg = MonitorConfig(min_duration_s=1.0)
    mon = CovarianceMonitor(cfg)
    run_ratio(mon, lambda t: 1.0, 0.0, 5.0)
    assert mon.level == OK
    trace = run_ratio(mon, lambda t: 0.25, 5.0, 10.0)  # 4x overconfident
    first_warn = min(t for t, lv in trace if lv == WARN)
    assert 6.0 - 1e-9 <= first_warn <= 6.0 + 0.1 + 1e-9
    trace = run_ratio(mon, lambda t: 0.05, 10.0, 15.0)  # 20x overconfident
    first_error = min(t for t, lv in trace if lv == ERROR)
    assert 11.0 - 1e-9 <= first_error <= 11.1 + 1e-9
    st = mon.status()
    assert st.level == ERROR and "0.05 along" in st.message


def test_too_large_a_covariance_warns_too():
    mon = CovarianceMonitor(MonitorConfig(min_duration_s=0.5))
    run_ratio(mon, lambda t: 5.0, 0.0, 2.0)
    assert mon.level == WARN


def test_a_spike_shorter_than_the_minimum_duration_does_not_raise():
    mon = CovarianceMonitor(MonitorConfig(min_duration_s=1.0))
    trace = run_ratio(mon, lambda t: 0.01 if 2.0 <= t < 2.8 else 1.0, 0.0, 6.0)
    assert all(lv == OK for _, lv in trace)


def test_hysteresis_keeps_the_level_until_well_below_its_threshold():
    mon = CovarianceMonitor(MonitorConfig(min_duration_s=0.5, hysteresis=0.8))
    run_ratio(mon, lambda t: 4.0, 0.0, 2.0)
    assert mon.level == WARN
    run_ratio(mon, lambda t: 2.6, 2.0, 6.0)  # below 3 but above 0.8 x 3 = 2.4
    assert mon.level == WARN
    trace = run_ratio(mon, lambda t: 2.0, 6.0, 9.0)
    assert mon.level == OK
    assert min(t for t, lv in trace if lv == OK) >= 6.5 - 1e-9
    run_ratio(mon, lambda t: 12.0, 9.0, 11.0)
    assert mon.level == ERROR
    run_ratio(mon, lambda t: 9.0, 11.0, 13.0)  # above 0.8 x 10: stays ERROR
    assert mon.level == ERROR
    run_ratio(mon, lambda t: 5.0, 13.0, 15.0)  # below 8, above 2.4: WARN
    assert mon.level == WARN


def test_stale_inputs_warn_with_the_topic_named():
    mon = CovarianceMonitor(MonitorConfig(stale_timeout_s=2.0), start_clock_s=100.0)
    assert mon.status(clock_s=101.0).level == OK
    feed(mon, 1, (0.1, 0.1), (0.1, 0.1), clock_s=101.0)
    st = mon.status(clock_s=102.5, names={"bound": "/zupt_node/analytic_pose"})
    assert st.level == OK
    mon.add_pose(2, *cov_of(0.1, 0.1), clock_s=104.0)
    mon.add_direction(2, 1.0, 0.0, clock_s=104.0)
    st = mon.status(clock_s=104.0, names={"bound": "/zupt_node/analytic_pose"})
    assert st.level == WARN
    assert "/zupt_node/analytic_pose stale (no message for 3 s)" in st.message
    never = CovarianceMonitor(MonitorConfig(stale_timeout_s=2.0), start_clock_s=0.0)
    st = never.status(clock_s=3.0, names={"pose": "/odometry/filtered"})
    assert st.level == WARN and "no message on /odometry/filtered yet" in st.message
    assert never.status().level == OK  # offline: no clock, never stale


def test_bad_inputs_are_counted_not_raised():
    mon = CovarianceMonitor()
    assert mon.add_pose(1, math.nan, 0.0, 1.0) is None
    assert mon.add_bound(1, -1.0, 0.0, 1.0) is None
    assert mon.add_direction(1, 0.0, 0.0) is None
    assert mon.add_direction(1, math.inf, 0.0) is None
    assert mon.rejected == {"pose": 1, "bound": 1, "direction": 2}
    v = feed(mon, 2, (0.1, 0.1), (0.0, 0.0))  # a zero bound: pair made, not valid
    assert v["bound_valid"] is False and math.isnan(v["ratio_parallel"])
    assert mon.level == OK and "bound not valid" in mon.status().message


@pytest.mark.parametrize("kwargs, match", [
    ({"warn_ratio": 1.0}, "warn_ratio"), ({"error_ratio": 2.0}, "error_ratio"),
    ({"hysteresis": 1.5}, "hysteresis"), ({"min_duration_s": -1.0}, "min_duration_s"),
    ({"cache_size": 0}, "cache_size"), ({"stale_timeout_s": math.nan}, "stale_timeout_s")])
def test_config_rejects_bad_values(kwargs, match):
    with pytest.raises(ValueError, match=match):
        MonitorConfig(**kwargs)


def test_monitor_columns_equal_the_pairwise_monitor():
    rng = np.random.default_rng(5)
    n = 400
    stamps = (np.arange(n) * 0.05 * NS).astype(np.int64)
    ratio = np.exp(np.cumsum(rng.normal(0.0, 0.15, n)))
    bp, bq = np.full(n, 0.3), np.full(n, 0.5)
    bp[:20] = np.nan  # the bound not known yet
    rp, rq, level = monitor_columns(stamps, 0.3 * ratio, 0.5 * ratio, bp, bq,
                                    MonitorConfig(min_duration_s=0.3))
    mon = CovarianceMonitor(MonitorConfig(min_duration_s=0.3))
    for k in range(20, n):
        feed(mon, int(stamps[k]), (0.3 * ratio[k], 0.5 * ratio[k]), (0.3, 0.5))
        assert level[k] == mon.level
    assert np.all(np.isnan(rp[:20])) and np.allclose(rq[20:], ratio[20:])
    assert level.max() >= WARN  # the random walk of the ratio leaves [1/3, 3]


def test_levels_are_suppressed_while_the_bounds_model_does_not_apply():
    """`set_bound_model(False, reason)`: bound_valid false, the ratios still computed, the level
    back to OK and held there, the message gives the reason; once the model applies again the
    level needs min_duration_s of its condition anew."""
    mon = CovarianceMonitor(MonitorConfig(min_duration_s=1.0))
    run_ratio(mon, lambda t: 0.05, 0.0, 3.0)
    assert mon.level == ERROR
    mon.set_bound_model(False, "VRW not negligible (ratio 0.46 > 0.1)")
    assert mon.level == OK
    trace = run_ratio(mon, lambda t: 0.05, 3.0, 8.0)
    assert all(lv == OK for _, lv in trace)
    st = mon.status()
    assert st.level == OK
    assert st.values["bound_valid"] is False and st.values["bound_model_applies"] is False
    assert st.values["ratio_parallel"] == pytest.approx(0.05)
    assert ("ratio levels suppressed: the bound's model does not apply (VRW not negligible "
            "(ratio 0.46 > 0.1)); sigma / bound 0.05 along, 0.05 across") in st.message
    mon.set_bound_model(True)
    trace = run_ratio(mon, lambda t: 0.05, 8.0, 10.0)
    assert min(t for t, lv in trace if lv == ERROR) >= 9.0 - 1e-9
    assert mon.status().values["bound_valid"] is True


def test_monitor_columns_suppress_rows_where_the_model_does_not_apply():
    n = 200
    stamps = (np.arange(n) * 0.05 * NS).astype(np.int64)
    applies = np.ones(n, dtype=bool)
    applies[100:] = False
    rp, rq, level = monitor_columns(stamps, np.full(n, 0.02), np.full(n, 0.05),
                                    np.full(n, 0.3), np.full(n, 0.5),
                                    MonitorConfig(min_duration_s=0.5), model_applies=applies)
    assert level[:100].max() == ERROR and level[100:].max() == OK
    np.testing.assert_allclose(rp, 0.02 / 0.3)  # the ratios are kept


def _rowwise_levels(stamps, sp, sq, bp, bq, applies, config):
    """The reference: `CovarianceMonitor.evaluate` row by row (what the live node does)."""
    mon = CovarianceMonitor(config)
    out = []
    for k in range(len(stamps)):
        if bool(applies[k]) != mon.bound_model_applies:
            mon.set_bound_model(bool(applies[k]), "" if applies[k] else "validity flags raised")
        mon.evaluate(int(stamps[k]), float(sp[k]), float(sq[k]), float(bp[k]), float(bq[k]))
        out.append(mon.level)
    return np.array(out), mon


@pytest.mark.parametrize("seed", range(12))
def test_monitor_columns_vectorised_equal_the_row_by_row_monitor(seed):
    """`monitor_columns` (numpy hold timers, a loop over level changes only) gives, row for row,
    the level `evaluate` gives, and leaves the same hysteresis state, over chunks of any size:
    random-walk ratios crossing both thresholds both ways, unknown / zero bounds, the model not
    applying in runs, epoch stamps (t_s = ns / 1e9 as `evaluate` rounds it), hold 0 or not."""
    rng = np.random.default_rng(seed)
    n = 3000
    config = MonitorConfig(min_duration_s=[0.0, 0.2, 0.37, 1.0][seed % 4],
                           hysteresis=[0.8, 1.0, 0.5][seed % 3])
    steps = rng.choice([1, 2, 5_000_000, 10_000_000, 2_500_000_000], n,
                       p=[0.01, 0.01, 0.48, 0.49, 0.01])
    stamps = 1_766_000_000_123_456_789 + np.cumsum(steps).astype(np.int64)
    ratio = np.exp(np.cumsum(rng.normal(0.0, 0.12, n)) + rng.normal(0.0, 0.02, n))
    ratio2 = ratio * np.exp(rng.normal(0.0, 0.3, n))
    bp, bq = np.full(n, 0.3), np.full(n, 0.5)
    bp[rng.random(n) < 0.02] = np.nan
    bq[rng.random(n) < 0.01] = 0.0
    sp, sq = 0.3 * ratio, 0.5 * ratio2
    applies = np.ones(n, dtype=bool)
    for start in rng.integers(0, n, 3):
        applies[start:start + rng.integers(1, 300)] = False
    ref, ref_mon = _rowwise_levels(stamps, sp, sq, bp, bq, applies, config)
    mon = CovarianceMonitor(config)
    cuts = np.sort(rng.integers(0, n, 6))
    parts = []
    for a, b in zip([0, *cuts], [*cuts, n], strict=True):
        rp, rq, level = monitor_columns(stamps[a:b], sp[a:b], sq[a:b], bp[a:b], bq[a:b],
                                        monitor=mon, model_applies=applies[a:b])
        parts.append(level)
        with np.errstate(divide="ignore", invalid="ignore"):
            np.testing.assert_array_equal(rp, np.where(bp[a:b] > 0, sp[a:b] / bp[a:b], np.nan))
    level = np.concatenate(parts)
    np.testing.assert_array_equal(level, ref)
    assert mon.level == ref_mon.level
    assert mon._above_since == ref_mon._above_since
    assert mon._below_since == ref_mon._below_since
    assert {OK, WARN, ERROR} <= set(ref.tolist())  # every level is visited
    assert np.count_nonzero(np.diff(ref)) >= 4  # and left again
