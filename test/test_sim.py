"""sim: simulated foot-IMU walks with exact truth, reproducible seeds and honest noise.

Specification: truth is exact (velocity, specific force and angular rate are the derivatives of
position and attitude) for the default gait and for the walk / fast walk / jog / run presets
(stride period 0.7-1.2 s, stance 20-60 %, 1.2-4 m/s), which add a heel-strike impact at the end
of each swing and a foot that keeps rolling and sliding at stance; measurements can be clipped
at a sensor range and a recording can start in motion; with the IMU on a lever above the
rolling point the truth stays exact and the IMU moves forward as the foot rolls in stance;
seeds reproduce, noise has the datasheet density.
"""

import dataclasses
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from zupt_ros.core import sim
from zupt_ros.core.so3 import quaternion_to_dcm


def _walk(**kw):
    kw.setdefault("rate_hz", 400.0)
    return sim.simulate_walk(n_strides=kw.pop("n_strides", 6), **kw)


def test_truth_velocity_is_the_derivative_of_truth_position():
    w = _walk(path="loop", n_strides=12)
    dt = 1.0 / w.rate_hz
    dp = np.diff(w.position_m, axis=0)
    trapezoid = 0.5 * (w.velocity_mps[1:] + w.velocity_mps[:-1]) * dt
    assert np.abs(dp - trapezoid).max() < 1e-5


def test_foot_is_exactly_still_during_stance_and_moves_in_swing():
    w = _walk()
    assert np.all(w.velocity_mps[w.stance] == 0.0)
    assert np.all(np.linalg.norm(w.velocity_mps[~w.stance], axis=1)[1:-1] > 0)
    # about half of each 1.1 s cycle is stance by default
    assert 0.5 < w.stance.mean() < 0.7


def test_specific_force_at_rest_is_gravity_up_in_any_mounting():
    w = _walk(mounting_rpy_rad=(0.4, -0.3, 1.0))
    c = quaternion_to_dcm(w.attitude_q_wxyz[0])
    f_nav = c @ w.accel_m_s2[0]
    assert np.allclose(f_nav, [0.0, 0.0, -9.80665], atol=1e-12)
    assert np.allclose(w.gyro_rad_s[w.stance], 0.0, atol=1e-12)


def test_gyro_integrates_to_the_truth_attitude():
    w = _walk(path="loop", n_strides=8, mounting_rpy_rad=(0.1, 0.2, 0.3))
    c = quaternion_to_dcm(w.attitude_q_wxyz)
    dt = 1.0 / w.rate_hz
    # relative rotation over one step equals exp(mean body rate * dt) to second order
    rel = np.einsum("nji,njk->nik", c[:-1], c[1:])
    omega_mean = 0.5 * (w.gyro_rad_s[1:] + w.gyro_rad_s[:-1]) * dt
    skew_part = 0.5 * (rel - np.transpose(rel, (0, 2, 1)))
    approx = np.stack([skew_part[:, 2, 1], skew_part[:, 0, 2], skew_part[:, 1, 0]], axis=1)
    assert np.abs(approx - omega_mean).max() < 1e-5


def test_loop_closes_and_straight_walk_heads_north():
    loop = _walk(path="loop", n_strides=16)
    assert np.allclose(loop.position_m[-1], 0.0, atol=1e-12)
    assert loop.distance_m() == pytest.approx(16 * 1.4, rel=1e-6)
    straight = _walk(n_strides=5)
    assert straight.position_m[-1, 0] == pytest.approx(5 * 1.4)
    assert straight.position_m[-1, 1] == 0.0


def test_noise_has_the_datasheet_density_and_seeds_reproduce():
    noise = sim.ImuNoise(arw_rad_per_sqrt_s=1e-3, vrw_m_s_per_sqrt_s=2e-3)
    a = _walk(noise=noise, seed=7, n_strides=20)
    b = _walk(noise=noise, seed=7, n_strides=20)
    clean = _walk(n_strides=20)
    assert np.array_equal(a.gyro_rad_s, b.gyro_rad_s)
    gyro_err = (a.gyro_rad_s - clean.gyro_rad_s).ravel()
    accel_err = (a.accel_m_s2 - clean.accel_m_s2).ravel()
    # per-sample sigma = density * sqrt(rate); 3 x ~10^4 samples give < 2 % sampling error
    assert gyro_err.std() == pytest.approx(1e-3 * math.sqrt(400), rel=0.03)
    assert accel_err.std() == pytest.approx(2e-3 * math.sqrt(400), rel=0.03)
    c = _walk(noise=noise, seed=8, n_strides=20)
    assert not np.array_equal(a.gyro_rad_s, c.gyro_rad_s)


def test_biases_are_added():
    noise = sim.ImuNoise(gyro_bias_rad_s=(0.01, 0.0, 0.0), accel_bias_m_s2=(0.0, 0.05, 0.0))
    a, clean = _walk(noise=noise), _walk()
    assert np.allclose(a.gyro_rad_s - clean.gyro_rad_s, [0.01, 0.0, 0.0])
    assert np.allclose(a.accel_m_s2 - clean.accel_m_s2, [0.0, 0.05, 0.0])


def test_gyro_scale_misalignment_turns_the_heading_by_its_first_order_transfer():
    """The gyro reads (I + M) w; integrated from the true start, the heading error it makes is,
    to first order, sum_ij M_ij A_ij with A = int g_b w^T dt (g_b = C_bn^T e_z, the vertical in
    the sensor frame): the transfer `bench/running_diagnostics.py` prints for real runs."""
    m = np.random.default_rng(7).normal(0.0, 0.01, (3, 3))  # 1 % scale and cross-axis
    kw = dict(path="loop", n_strides=16, gait="run", rate_hz=200.0)
    noisy = _walk(noise=sim.ImuNoise(gyro_scale_misalignment=tuple(m.ravel())), **kw)
    clean = _walk(**kw)
    w = clean.true_gyro_rad_s
    np.testing.assert_allclose(noisy.gyro_rad_s, w @ (np.eye(3) + m).T, atol=1e-12)
    dt = 1.0 / clean.rate_hz
    c = clean.attitude_dcm

    def integrate(gyro):  # right-multiplied body increments at the midpoint rate
        steps = Rotation.from_rotvec(0.5 * (gyro[1:] + gyro[:-1]) * dt)
        rot = Rotation.from_matrix(c[0])
        for k in range(len(steps)):
            rot = rot * steps[k]
        return rot.as_matrix()

    err = Rotation.from_matrix(integrate(noisy.gyro_rad_s) @ integrate(w).T).as_rotvec()
    g_b = c[:, 2, :]  # third row of C_bn: e_z in the sensor frame
    # trapezoid (the running swing's sharp peaks: a rectangle rule is 30 % off at 200 Hz)
    a = np.einsum("ni,nj->ij", 0.5 * (g_b[1:] + g_b[:-1]), 0.5 * (w[1:] + w[:-1])) * dt
    predicted = float(np.sum(m * a))
    assert abs(predicted) > math.radians(0.5)  # a visible effect
    assert err[2] == pytest.approx(predicted, rel=0.05)


def test_heading_rate_scale_scales_the_turn_about_the_vertical_only():
    """`ImuNoise.heading_rate_scale` e (and e_k per stride) is the filter's scale model: the
    gyro reads w + e (u . w) u (u the vertical in the sensor frame), so the rate about the
    vertical is (1 + e) times the truth and the rest is unchanged; a loop's net turn D is
    read as D + e D + sum_k e_k D_k (D_k the turn of stride k)."""
    e, e_k = 0.02, (0.0, 0.01, -0.03)
    kw = dict(path="loop", n_strides=12, mounting_rpy_rad=(0.1, -0.2, 0.0))
    clean = _walk(**kw)
    noisy = _walk(noise=sim.ImuNoise(heading_rate_scale=e, heading_rate_scale_per_stride=e_k),
                  **kw)
    w, up = clean.true_gyro_rad_s, clean.attitude_dcm[:, 2, :]
    vertical = np.einsum("ni,ni->n", up, w)
    t_walk = clean.t_s - 2.0  # the default initial rest
    stride = np.floor(t_walk / clean.gait.stride_period_s + 1e-9).astype(int)
    scale = e + np.where((stride >= 0) & (stride < 3), np.take(e_k, np.clip(stride, 0, 2)), 0.0)
    np.testing.assert_allclose(np.einsum("ni,ni->n", up, noisy.gyro_rad_s),
                               (1.0 + scale) * vertical, atol=1e-12)
    across = noisy.gyro_rad_s - up * np.einsum("ni,ni->n", up, noisy.gyro_rad_s)[:, None]
    np.testing.assert_allclose(across, w - up * vertical[:, None], atol=1e-12)
    turn = np.sum(vertical) / clean.rate_hz
    assert abs(turn) > 5.0  # the loop's turn (12 strides: 330 deg)
    noisy_turn = np.sum(np.einsum("ni,ni->n", up, noisy.gyro_rad_s)) / clean.rate_hz
    assert noisy_turn - turn == pytest.approx(
        e * turn + sum(np.sum(vertical[stride == k]) / clean.rate_hz * e_k[k]
                       for k in range(3)), abs=1e-9)


def test_gait_cycle_profile_is_one_cycle_starting_in_stance():
    gait = sim.GaitSpec()
    t, f, stance = sim.gait_cycle_profile(100.0, gait)
    assert len(t) == 110 and f.shape == (110, 3)
    assert stance[0] and not stance[-1]
    assert stance.sum() == pytest.approx(gait.stance_s * 100, abs=1)
    assert np.allclose(f[stance], [0.0, 0.0, -9.80665])


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="stance_s"):
        sim.simulate_walk(10, gait=sim.GaitSpec(stride_period_s=1.0, stance_s=1.2))
    with pytest.raises(ValueError, match="path"):
        sim.simulate_walk(10, path="zigzag")
    with pytest.raises(ValueError, match="duration_s or n_strides"):
        sim.simulate_walk()


def test_walk_is_written_as_a_real_ros2_bag_with_truth(tmp_path):
    from zupt_ros.io import bagio

    w = _walk(rate_hz=100.0, n_strides=3, noise=sim.ImuNoise(1e-4, 1e-3))
    bag = tmp_path / "walk"
    truth = tmp_path / "truth.csv"
    bagio.write_walk_bag(w, bag, truth, stamp_offset_s=1000.0)
    rec = bagio.read_imu_bag(bag)
    assert np.allclose(rec.t_s, w.t_s + 1000.0, atol=1e-9)
    assert np.array_equal(rec.gyro_rad_s, w.gyro_rad_s)
    assert np.array_equal(rec.accel_m_s2, w.accel_m_s2)
    table = np.loadtxt(truth, delimiter=",", skiprows=1)
    assert table.shape == (len(w.t_s), 12)
    assert np.allclose(table[:, 1:4], w.position_m, atol=1e-9)


# ---------------------------------------------------------------------------------------------
# Gaits: walk, fast walk, jog and run, with impacts, a foot never quite still, clipping and a
# start in motion


@pytest.mark.parametrize("name", sorted(sim.GAITS))
def test_gait_presets_span_walking_to_running(name):
    g = sim.GAITS[name]
    assert 0.7 <= g.stride_period_s <= 1.2
    assert 0.2 <= g.stance_s / g.stride_period_s <= 0.6
    assert 1.2 <= g.mean_speed_mps <= 4.0


@pytest.mark.parametrize("name", sorted(sim.GAITS))
def test_every_gait_keeps_exact_truth(name):
    """Velocity is the derivative of position, specific force that of velocity (plus gravity),
    and the gyro integrates to the attitude, with impacts and stance motion included. The two
    instants where the heel-to-toe roll starts and stops (walk start, last stance end) carry a
    rate step and are left out of the attitude check."""
    w = sim.simulate_walk(n_strides=6, rate_hz=2000.0, gait=name, seed=None)
    dt = 1.0 / w.rate_hz
    trapezoid = 0.5 * (w.velocity_mps[1:] + w.velocity_mps[:-1]) * dt
    assert np.abs(np.diff(w.position_m, axis=0) - trapezoid).max() < 1e-6
    c = w.attitude_dcm
    acc_nav = np.gradient(w.velocity_mps, dt, axis=0)
    f_nav = np.einsum("nij,nj->ni", c, w.accel_m_s2)
    assert np.abs((acc_nav - [0, 0, 9.80665] - f_nav)[2:-2]).max() < 0.02 * sim.GAITS[
        name].impact_peak_m_s2
    rel = np.einsum("nji,njk->nik", c[:-1], c[1:])
    omega_mean = 0.5 * (w.gyro_rad_s[1:] + w.gyro_rad_s[:-1]) * dt
    skew = 0.5 * (rel - np.transpose(rel, (0, 2, 1)))
    err = np.abs(np.stack([skew[:, 2, 1], skew[:, 0, 2], skew[:, 1, 0]], axis=1) - omega_mean)
    steps = np.flatnonzero(err.max(axis=1) > 1e-6)
    assert len(steps) <= 2, steps


@pytest.mark.parametrize("name", sorted(sim.GAITS))
def test_the_foot_is_never_perfectly_still_in_a_stance_after_a_swing(name):
    g = sim.GAITS[name]
    w = sim.simulate_walk(n_strides=8, rate_hz=400.0, gait=name, seed=None)
    walking = (w.t_s > 2.0 + g.stance_s) & (w.t_s < 2.0 + 8 * g.stride_period_s)
    inner = walking & w.stance
    rate = np.linalg.norm(w.true_gyro_rad_s[inner], axis=1)
    assert rate.min() == pytest.approx(g.stance_rate_rad_s, rel=1e-6)  # the heel-to-toe roll
    speed = np.linalg.norm(w.velocity_mps[inner], axis=1)
    assert 0.9 * g.stance_speed_mps < speed.max() <= g.stance_speed_mps * (1 + 1e-6)
    # the impact: a specific-force change of the stated size at the end of each swing
    soft = sim.simulate_walk(n_strides=8, rate_hz=400.0, seed=None,
                             gait=dataclasses.replace(g, impact_peak_m_s2=0.0))
    change = np.linalg.norm(w.specific_force_nav_m_s2 - soft.specific_force_nav_m_s2, axis=1)
    assert change.max() == pytest.approx(g.impact_peak_m_s2, rel=1e-3)
    hits = np.flatnonzero(change > 1e-9)
    phase = (w.t_s[hits] - 2.0) % g.stride_period_s
    assert (phase >= g.stride_period_s - g.impact_s - 1e-9).all()


def test_clipping_flat_tops_each_axis_at_the_range():
    w = sim.simulate_walk(n_strides=6, rate_hz=200.0, gait="run", seed=None)
    clipped = sim.simulate_walk(n_strides=6, rate_hz=200.0, gait="run", seed=None,
                                gyro_range_rad_s=math.radians(500.0), accel_range_m_s2=50.0)
    assert np.abs(clipped.gyro_rad_s).max() == math.radians(500.0)
    assert np.abs(clipped.accel_m_s2).max() == 50.0
    flat = np.abs(w.gyro_rad_s) > math.radians(500.0)
    assert 0.02 < flat.any(axis=1).mean() < 0.3  # as on real runs: 2-21 % of the samples
    same = ~flat.any(axis=1) & (np.abs(w.accel_m_s2) <= 50.0).all(axis=1)
    assert np.array_equal(clipped.gyro_rad_s[same], w.gyro_rad_s[same])
    assert np.array_equal(clipped.position_m, w.position_m)  # the truth is not clipped


def test_a_start_in_motion_has_no_initial_rest():
    full = sim.simulate_walk(n_strides=5, rate_hz=100.0, gait="jog", seed=None)
    w = sim.simulate_walk(n_strides=5, rate_hz=100.0, gait="jog", seed=None,
                          start_in_motion=True)
    g = sim.GAITS["jog"]
    assert w.t_s[0] == pytest.approx(2.0 + g.stance_s + 0.5 * g.swing_s, abs=0.01)
    assert not w.stance[0] and np.linalg.norm(w.velocity_mps[0]) > 1.0
    k = len(full.t_s) - len(w.t_s)
    assert np.array_equal(w.gyro_rad_s, full.gyro_rad_s[k:])
    assert np.array_equal(w.position_m, full.position_m[k:])


def test_unknown_gait_name_is_refused():
    with pytest.raises(ValueError, match="unknown gait"):
        sim.simulate_walk(10, gait="moonwalk")


# ---------------------------------------------------------------------------------------------
# The IMU above the point the foot rolls about (GaitSpec.roll_lever_m)


def _lever_walk(name, h_m, path="loop", **kw):
    gait = dataclasses.replace(sim.GAITS[name], roll_lever_m=h_m)
    return sim.simulate_walk(n_strides=kw.pop("n_strides", 6), rate_hz=kw.pop("rate_hz", 2000.0),
                             gait=gait, seed=None, path=path, **kw)


@pytest.mark.parametrize("name", sorted(sim.GAITS))
def test_the_imu_on_a_lever_keeps_exact_truth(name):
    """With the IMU 0.1 m above the rolling point, position, velocity and specific force stay
    each other's derivatives, in stance, swing and across both swing ends, on a turning walk;
    the rotation (gyro, attitude) is the foot's, unchanged. Only the two instants where the
    heel-to-toe roll starts and stops (walk start, last stance end: a rate step, so a step of
    h times it in the lever's velocity) are left out, as in the attitude check above."""
    w = _lever_walk(name, 0.1)
    plain = _lever_walk(name, 0.0)
    np.testing.assert_array_equal(w.gyro_rad_s, plain.gyro_rad_s)
    np.testing.assert_array_equal(w.attitude_q_wxyz, plain.attitude_q_wxyz)
    dt = 1.0 / w.rate_hz
    t_steps = [2.0, 2.0 + 6 * sim.GAITS[name].stride_period_s + sim.GAITS[name].stance_s]
    near = np.zeros(len(w.t_s), dtype=bool)
    for t in t_steps:
        near |= np.abs(w.t_s - t) <= 2.5 * dt
    trapezoid = 0.5 * (w.velocity_mps[1:] + w.velocity_mps[:-1]) * dt
    err_v = np.abs(np.diff(w.position_m, axis=0) - trapezoid).max(axis=1)
    assert err_v[~near[1:]].max() < 1e-6
    assert err_v[near[1:]].max() > 1e-6  # the two steps are there (the check could fail)
    acc_nav = np.gradient(w.velocity_mps, dt, axis=0)
    f_nav = np.einsum("nij,nj->ni", w.attitude_dcm, w.accel_m_s2)
    err_f = np.abs(acc_nav - [0, 0, 9.80665] - f_nav).max(axis=1)
    assert err_f[2:-2][~near[2:-2]].max() < 0.02 * sim.GAITS[name].impact_peak_m_s2
    # the lever changed the motion: the IMU moves by centimetres against the rolling point
    assert np.abs(w.position_m - plain.position_m).max() > 0.04


@pytest.mark.parametrize("name", ["walk", "run"])
def test_the_imu_on_a_lever_moves_forward_while_the_foot_rolls_in_stance(name):
    """r = h up_b: rolling at pitch rate -R, the IMU moves at omega x r = R h (cos p, 0, -sin p)
    (heading north) against the rolling point, and over a whole stance (pitch +roll to -roll)
    by 2 h sin(roll) forward; over a whole gait cycle the rigid foot comes back to the same
    pitch, so every stride keeps its length."""
    g, h = sim.GAITS[name], 0.1
    w = _lever_walk(name, h, path="straight", n_strides=6, rate_hz=400.0)
    plain = _lever_walk(name, 0.0, path="straight", n_strides=6, rate_hz=400.0)
    inner = w.stance & (w.t_s > 2.0 + g.stance_s) & (w.t_s < 2.0 + 6 * g.stride_period_s)
    pitch = -np.arcsin(np.clip(w.attitude_dcm[:, 2, 0], -1, 1))  # C_bn[2, 0] = -sin p (no mount)
    dv = (w.velocity_mps - plain.velocity_mps)[inner]
    rate = g.stance_rate_rad_s
    want = rate * h * np.stack([np.cos(pitch[inner]), 0 * pitch[inner], -np.sin(pitch[inner])],
                               axis=1)
    np.testing.assert_allclose(dv, want, atol=1e-12)
    roll = 0.5 * rate * g.stance_s
    for k in range(1, 6):
        t0 = 2.0 + k * g.stride_period_s
        a = int(np.searchsorted(w.t_s, t0 - 1e-9))
        b = int(np.searchsorted(w.t_s, t0 + g.stance_s - 1e-9))  # first swing sample
        moved = (w.position_m[b] - plain.position_m[b]) - (w.position_m[a] - plain.position_m[a])
        assert moved[0] == pytest.approx(2 * h * math.sin(roll), rel=0.02)  # (one sample's roll)
        nxt = int(np.searchsorted(w.t_s, t0 + g.stride_period_s - 1e-9))
        assert w.position_m[nxt, 0] - w.position_m[a, 0] == pytest.approx(g.stride_length_m,
                                                                          abs=1e-9)


def test_stance_velocity_in_the_truth_meets_its_knots_and_keeps_the_trapezoid():
    """`sim.with_stance_velocity`: the foot moves in every stance after the initial rest at
    knots of the filter's ZUPT decimation (first stance sample, then every m-th, m = round(tau
    rate)) drawn N(0, w^2) plus one N(0, s^2) common to the stance; the added velocity is the
    trapezoid of the added specific force (what the filter integrates) and its position the
    trapezoid of it; the initial rest and the swings away from the ramps keep the plain truth.
    Over many knots the per-axis variance is w^2 + s^2 and two knots of one stance share s^2."""
    w_mps, s_mps, tau, rate = 0.05, 0.03, 0.02, 200.0
    plain = sim.simulate_walk(n_strides=200, rate_hz=rate, gait="walk", seed=None)
    walk = sim.with_stance_velocity(plain, np.random.default_rng(5), w_mps, tau, s_mps)
    dt, m = 1.0 / rate, 4
    dv = walk.velocity_mps - plain.velocity_mps
    acc = walk.specific_force_nav_m_s2 - plain.specific_force_nav_m_s2
    np.testing.assert_allclose(np.diff(dv, axis=0), 0.5 * (acc[1:] + acc[:-1]) * dt,
                               atol=1e-12)
    dp = walk.position_m - plain.position_m
    np.testing.assert_allclose(np.diff(dp, axis=0), 0.5 * (dv[1:] + dv[:-1]) * dt, atol=1e-12)
    f_body = np.einsum("nji,nj->ni", walk.attitude_dcm, acc)
    np.testing.assert_allclose(walk.accel_m_s2 - plain.accel_m_s2, f_body, atol=1e-12)
    starts = np.flatnonzero(np.diff(plain.stance.astype(int), prepend=0) == 1)
    ends = np.flatnonzero(np.diff(plain.stance.astype(int), append=0) == -1)
    assert starts[0] == 0 and np.all(dv[:ends[0] - m + 1] == 0.0)  # the initial rest is still
    firsts, seconds = [], []
    for a, b, nxt in zip(starts[1:-1], ends[1:-1], starts[2:], strict=True):
        assert np.abs(dv[b + m:nxt - m]).max() < 1e-12  # the swing between the ramps
        firsts.append(dv[a])
        seconds.append(dv[a + m])
    firsts, seconds = np.array(firsts), np.array(seconds)
    var = np.var(np.concatenate([firsts, seconds]), axis=0)
    cov = np.mean(firsts * seconds, axis=0)
    # 199 stances x 3 axes: the sample variance's relative sigma ~ sqrt(2 / 1194) = 4 %
    assert np.all(np.abs(var / (w_mps**2 + s_mps**2) - 1.0) < 0.2), var
    assert np.all(np.abs(cov / s_mps**2 - 1.0) < 0.5), cov
    with pytest.raises(ValueError, match=">= 2 samples"):
        sim.with_stance_velocity(plain, np.random.default_rng(0), w_mps, 0.005, s_mps)
