"""Specification of zupt_ros.ros.output_policy: what is published when, and what it holds.

When (`PublicationSchedule`), over accepted samples only:
- a tick is the first sample at or after each point of a round(1e9 / rate) ns grid that starts
  at the first sample; stance goes out at ticks and at every change of the flag;
- pose / odometry / analytic pose: while aligned, at ticks and at the first sample of each
  aligned stretch, plus every stance onset with ``publish_on_stance``;
- path: one pose per footfall: at each alignment start and at each stance onset after a swing
  of at least FOOTFALL_MIN_SWING_S (a stance split by a flicker is one footfall; on the real
  x-io walk the path holds one pose per stride);
- TF: the child frame is frames.body, else the IMU frame_id, else imu_link; the transform is
  the pose's position and unit orientation, none for a non-finite pose;
- `select` (chunks) makes the decisions of `step` (one by one), in any chunking.
What (`navigation_records`): ENU via `frames`; the twist's angular rate is the gyro less the
filter's bias at that sample; the analytic pose only where both analytic sigmas are known, with
them as its horizontal principal sigmas; the walking direction as a unit ENU vector (z = 0) along
the analytic pose's parallel axis; stacked rows equal one-row `state_records` bit for bit
(both through `frames`, the one NED -> ENU home: stacks, or its one-sample path).
"""

import numpy as np
import pytest

from zupt_ros.core.config import NavConfig
from zupt_ros.core.pipeline import Navigator
from zupt_ros.core.sim import ImuNoise, simulate_walk
from zupt_ros.core.so3 import quaternion_to_dcm
from zupt_ros.ros import frames
from zupt_ros.ros.output_policy import (
    FOOTFALL_MIN_SWING_S,
    NAVIGATION,
    PATH,
    STANCE,
    PublicationSchedule,
    child_frame_id,
    navigation_records,
    state_records,
    transform_record,
)


def _stream(n=3000, seed=5):
    rng = np.random.default_rng(seed)
    stamps = np.cumsum(rng.integers(1_000_000, 9_000_000, size=n)).astype(np.int64)
    accepted = rng.random(n) > 0.05
    stance = (np.arange(n) // 37) % 2 == 0
    aligned = (np.arange(n) > 400) & ~((np.arange(n) > 1500) & (np.arange(n) < 1600))
    return stamps, accepted, stance, aligned


@pytest.mark.parametrize("on_stance", [False, True])
def test_select_equals_step_in_any_chunking(on_stance):
    stamps, accepted, stance, aligned = _stream()
    one = PublicationSchedule(50.0, on_stance)
    expected = ([], [], [])
    for k in np.flatnonzero(accepted).tolist():
        flags = one.step(int(stamps[k]), bool(stance[k]), bool(aligned[k]))
        for i, bit in enumerate((STANCE, NAVIGATION, PATH)):
            if flags & bit:
                expected[i].append(k)
    n = stamps.size
    for cuts in ([], [1], [500, 501, 1599, 1600], list(range(7, n, 211))):
        sched = PublicationSchedule(50.0, on_stance)
        got = ([], [], [])
        for a, b in zip([0, *cuts], [*cuts, n], strict=True):
            for i, idx in enumerate(sched.select(stamps[a:b], accepted[a:b], stance[a:b],
                                                 aligned[a:b])):
                got[i].extend((idx + a).tolist())
        assert got == expected


def _state(sched):
    return (sched.next_tick_ns, sched.stance_prev, sched.aligned_prev, sched.stance_end_ns,
            sched._last_ns)


@pytest.mark.parametrize("seed", range(10))
def test_select_vectorised_equals_step_on_random_streams(seed):
    """`select`'s numpy path (non-decreasing stamps) gives `step`'s flags and leaves its state,
    over random chunks of streams with stance flickers (swings shorter and longer than
    FOOTFALL_MIN_SWING_S), alignment lost and regained, repeated stamps, gaps of many periods,
    rejected samples, publish_on_stance either way, a `reset` / `configure` between chunks; a
    chunk whose stamps go back takes `step` itself."""
    rng = np.random.default_rng(100 + seed)
    n = 4000
    steps = rng.choice([0, 1_250_000, 5_000_000, 20_000_000, 700_000_000], n,
                       p=[0.02, 0.6, 0.3, 0.07, 0.01])
    stamps = 1_766_000_000_000_000_000 + np.cumsum(steps).astype(np.int64)
    if seed % 3 == 0:
        stamps[rng.integers(1, n, 3)] -= 50_000_000  # stamps going back: the loop
    stance = np.repeat(rng.random(n // 4) < 0.5, 4)[:n] ^ (rng.random(n) < 0.03)
    aligned = np.repeat(rng.random(n // 50) < 0.85, 50)[:n]
    accepted = rng.random(n) > 0.03
    on_stance = bool(seed % 2)
    rate = [50.0, 200.0, 800.0, 7.0][seed % 4]
    ref, fast = PublicationSchedule(rate, on_stance), PublicationSchedule(rate, on_stance)
    cuts = np.sort(rng.integers(0, n, 8)).tolist()
    footfalls = 0
    for i, (a, b) in enumerate(zip([0, *cuts], [*cuts, n], strict=True)):
        if i == 3:
            ref.reset()
            fast.reset()
        if i == 5:
            ref.configure(rate * 2, not on_stance)
            fast.configure(rate * 2, not on_stance)
        expected = ([], [], [])
        for k in np.flatnonzero(accepted[a:b]).tolist():
            flags = ref.step(int(stamps[a + k]), bool(stance[a + k]), bool(aligned[a + k]))
            for j, bit in enumerate((STANCE, NAVIGATION, PATH)):
                if flags & bit:
                    expected[j].append(k)
        got = fast.select(stamps[a:b], accepted[a:b], stance[a:b], aligned[a:b])
        assert tuple(g.tolist() for g in got) == expected
        assert all(g.dtype == np.int64 for g in got)
        assert _state(fast) == _state(ref)
        footfalls += len(expected[2])
    assert footfalls > 10  # footfalls were decided


def test_the_rules():
    stamps, accepted, stance, aligned = _stream()
    stance_idx, nav_idx, path_idx = PublicationSchedule(50.0).select(stamps, accepted, stance,
                                                                     aligned)
    acc = np.flatnonzero(accepted)
    grid = stamps[acc[0]] + 20_000_000 * np.arange(
        (stamps[-1] - stamps[acc[0]]) // 20_000_000 + 1)
    ticks = np.unique(acc[np.searchsorted(stamps[acc], grid)])
    changes = acc[1:][stance[acc][1:] != stance[acc][:-1]]
    np.testing.assert_array_equal(stance_idx, np.union1d(ticks, changes))
    starts = [acc[acc > 400][0], acc[acc >= 1600][0]]
    np.testing.assert_array_equal(nav_idx, np.union1d(ticks[aligned[ticks]], starts))
    onsets = acc[1:][stance[acc][1:] & ~stance[acc][:-1]]
    footfalls = []
    for k in onsets[aligned[onsets]]:
        before = acc[(acc < k) & stance[acc] & aligned[acc]]  # aligned stance samples before k
        stretch = before[(before > 400) if k < 1500 else (before >= 1600)]
        if not stretch.size or stamps[k] - stamps[stretch[-1]] >= FOOTFALL_MIN_SWING_S * 1e9:
            footfalls.append(k)
    assert 0 < len(footfalls) < len(onsets[aligned[onsets]])  # both kinds occur
    np.testing.assert_array_equal(path_idx, np.union1d(footfalls, starts))
    assert accepted[np.concatenate([stance_idx, nav_idx, path_idx])].all()
    # publish_on_stance adds the aligned onsets to the navigation outputs
    _, nav_on, _ = PublicationSchedule(50.0, True).select(stamps, accepted, stance, aligned)
    np.testing.assert_array_equal(nav_on, np.union1d(nav_idx, onsets[aligned[onsets]]))


def test_a_new_setting_or_reset_restarts_the_grid():
    sched = PublicationSchedule(10.0)
    assert sched.step(1_000, False, True) == STANCE | NAVIGATION | PATH
    assert sched.step(50_000_000, False, True) == 0
    sched.configure(100.0, False)
    assert sched.step(60_000_000, False, True) == STANCE | NAVIGATION  # a new grid
    sched.reset()
    assert sched.step(61_000_000, False, True) == STANCE | NAVIGATION | PATH


def test_a_stance_split_by_a_flicker_is_one_footfall():
    """100 Hz: stance, a 0.1 s flicker, stance again, then a real 0.5 s swing, a stance."""
    pattern = [True] * 20 + [False] * 10 + [True] * 20 + [False] * 50 + [True] * 20
    sched = PublicationSchedule(1.0)
    path = [k for k, st in enumerate(pattern)
            if sched.step(10_000_000 * (k + 1), st, True) & PATH]
    assert path == [0, 100]  # the alignment start and the footfall after the real swing
    sched.reset()  # a swing of exactly the minimum counts
    gap = round(FOOTFALL_MIN_SWING_S * 100)
    pattern = [True] * 5 + [False] * (gap - 1) + [True] * 5
    path = [k for k, st in enumerate(pattern)
            if sched.step(10_000_000 * (k + 1), st, True) & PATH]
    assert path == [0, 5 + gap - 1]


def test_the_path_of_the_real_xio_walk_holds_one_pose_per_stride(data_dir):
    """The shipped x-io walk (default detector): its stance onsets include flickers (30 onsets
    for 16 strides before this rule); ~/path gets one pose per stride (+ the alignment)."""
    from zupt_ros.io import bagio

    rec = bagio.read_imu_bag(data_dir.parent.parent / "data" / "xio_short_walk" / "bag")
    nav = Navigator(NavConfig())
    t = rec.t_s - rec.t_s[0]
    res = nav.run(t, rec.gyro_rad_s, rec.accel_m_s2)
    stamps = np.round(t * 1e9).astype(np.int64) + 1
    _, _, path_idx = PublicationSchedule(50.0).select(stamps, res.accepted, res.stance,
                                                      res.aligned)
    live = res.stance & res.aligned
    onsets = np.count_nonzero(live[1:] & ~live[:-1])
    assert onsets > nav.gait.strides + 5  # flickers are there
    assert abs(len(path_idx) - (nav.gait.strides + 1)) <= 1


def test_child_frame_and_transform():
    assert child_frame_id("", "left_foot_imu") == "left_foot_imu"
    assert child_frame_id("foot", "left_foot_imu") == "foot"
    assert child_frame_id("", "") == "imu_link" and child_frame_id("", None) == "imu_link"
    rec = navigation_records([7], [[1.0, 2.0, -3.0]], [[np.cos(0.2), 0.0, 0.0, np.sin(0.2)]],
                             np.zeros((1, 3)), np.eye(9)[None], np.zeros((1, 3)),
                             np.zeros((1, 3)), [np.nan], [np.nan], [[1.0, 0.0]], 1e-6)
    tf = transform_record(rec, 0, "odom", "left_foot_imu")
    assert (tf.stamp_ns, tf.parent_frame, tf.child_frame) == (7, "odom", "left_foot_imu")
    assert tf.translation_m == (2.0, 1.0, 3.0)  # NED (1, 2, -3) in ENU
    np.testing.assert_allclose(tf.rotation_xyzw, rec.orientation_xyzw[0], atol=1e-15)
    assert np.linalg.norm(tf.rotation_xyzw) == pytest.approx(1.0, abs=1e-15)
    rec.position_m[0, 0] = np.nan
    assert transform_record(rec, 0, "odom", "x") is None


@pytest.fixture(scope="module")
def walk_result():
    cfg = NavConfig()
    walk = simulate_walk(16, rate_hz=100.0, seed=3,
                         noise=ImuNoise(cfg.imu.arw_rad_per_sqrt_s, cfg.imu.vrw_m_s_per_sqrt_s))
    nav = Navigator(cfg, rate_hz=100.0)
    states = [nav.push(walk.t_s[k], walk.gyro_rad_s[k], walk.accel_m_s2[k])
              for k in range(len(walk.t_s))]
    res = Navigator(cfg).run(walk.t_s, walk.gyro_rad_s, walk.accel_m_s2,
                             keep_full_covariance=True)
    return cfg, walk, states, res


def test_records_are_the_navigator_state_in_enu(walk_result):
    cfg, walk, states, res = walk_result
    stamps = np.round(walk.t_s * 1e9).astype(np.int64) + 5
    var = cfg.imu.arw_rad_per_sqrt_s**2 * 100.0
    rec = navigation_records(stamps, res.position, res.attitude, res.velocity, res.covariance,
                             walk.gyro_rad_s, res.gyro_bias, res.sigma_par_analytic,
                             res.sigma_perp_analytic, res.walking_direction_ne, var)
    assert len(rec) == len(walk.t_s)
    np.testing.assert_array_equal(rec.stamp_ns, stamps)
    p = res.position
    np.testing.assert_array_equal(rec.position_m, np.column_stack([p[:, 1], p[:, 0], -p[:, 2]]))
    k = len(p) - 1
    c_bn = quaternion_to_dcm(res.attitude[k])
    assert abs(np.dot(rec.orientation_xyzw[k], frames.c_bn_to_enu_quaternion_xyzw(c_bn))) == (
        pytest.approx(1.0, abs=1e-12))
    np.testing.assert_allclose(rec.linear_velocity_m_s[k], c_bn.T @ res.velocity[k], atol=1e-12)
    np.testing.assert_array_equal(rec.angular_velocity_rad_s, walk.gyro_rad_s - res.gyro_bias)
    assert np.abs(res.gyro_bias).max() > 0  # the 15-state filter estimates it per sample
    np.testing.assert_array_equal(rec.pose_covariance, frames.pose_covariance_enu(res.covariance))
    known = np.isfinite(res.sigma_par_analytic) & np.isfinite(res.sigma_perp_analytic)
    np.testing.assert_array_equal(rec.has_analytic, known)
    assert 0 < known.sum() < len(known)
    assert np.isnan(rec.analytic_covariance[~known]).all()
    j = np.flatnonzero(known)[-1]
    eig = np.linalg.eigvalsh(rec.analytic_covariance[j][:2, :2])
    np.testing.assert_allclose(eig, sorted([res.sigma_par_analytic[j] ** 2,
                                            res.sigma_perp_analytic[j] ** 2]), rtol=1e-9)
    assert np.all(np.linalg.eigvalsh(rec.twist_covariance[known]) > 0)
    # the walking direction: unit, ENU (east, north, 0) of the navigator's (north, east)
    d = res.walking_direction_ne
    np.testing.assert_allclose(rec.walking_direction,
                               np.column_stack([d[:, 1], d[:, 0], np.zeros(len(d))]), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(rec.walking_direction, axis=1), 1.0, rtol=1e-12)
    # the major axis of the analytic pose lies along (or across) that direction
    u = rec.walking_direction[j, :2]
    c = rec.analytic_covariance[j][:2, :2]
    assert u @ c @ u == pytest.approx(res.sigma_par_analytic[j] ** 2, rel=1e-9)


def test_one_state_gives_the_row_of_the_stack(walk_result):
    cfg, walk, states, res = walk_result
    var = cfg.imu.arw_rad_per_sqrt_s**2 * 100.0
    # one row takes `frames`' plain-float path: every 40th row, before and after alignment,
    # against the same rows as one stack
    rows = [int(np.argmax(res.aligned)), *range(0, len(states), 40), len(states) - 1]
    sts = [states[k] for k in rows]
    stack = navigation_records(
        [123 + k for k in rows], np.array([st.position_m for st in sts]),
        np.array([st.attitude_q for st in sts]), np.array([st.velocity_mps for st in sts]),
        np.array([st.covariance for st in sts]), walk.gyro_rad_s[rows],
        np.array([st.gyro_bias_rad_s for st in sts]), [st.sigma_par_analytic_m for st in sts],
        [st.sigma_perp_analytic_m for st in sts],
        np.array([st.walking_direction_ne for st in sts]), var)
    assert stack.has_analytic.any() and not stack.has_analytic.all()
    for i, (k, st) in enumerate(zip(rows, sts, strict=True)):
        one = state_records(st, 123 + k, walk.gyro_rad_s[k], var)
        for name in ("stamp_ns", "position_m", "orientation_xyzw", "pose_covariance",
                     "linear_velocity_m_s", "angular_velocity_rad_s", "twist_covariance",
                     "has_analytic", "analytic_covariance", "walking_direction"):
            np.testing.assert_array_equal(getattr(one, name), getattr(stack, name)[i:i + 1])
        # streaming and batch navigator outputs give the same records
        np.testing.assert_allclose(one.position_m[0], frames.ned_to_enu_vector(res.position[k]),
                                   atol=1e-9)
