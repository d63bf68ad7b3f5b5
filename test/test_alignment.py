"""alignment: coarse levelling at a rest, and when a rest may be used.

Specification:
- a rest that lasts ``rest_s`` aligns at once on its samples; a shorter one aligns when it ends,
  if it lasted ``min_rest_s``; roll and pitch level the mean specific force (any mounting);
- a recording that starts in motion (no initial rest) aligns at its first detected stance, also
  through the Navigator and the real replay path, and then navigates;
- a rest whose |mean specific force| is outside the gravity band (9.0-10.6 m/s^2) is refused
  and counted, and the next plausible rest aligns;
- the tilt sigma covers the residual motion of a short stance, not only white noise;
- a gap resets the samples collected so far.
"""

import math

import numpy as np
import pytest

from zupt_ros import NavConfig, Navigator
from zupt_ros.core import units
from zupt_ros.core.alignment import Aligner
from zupt_ros.core.sim import ImuNoise, simulate_walk
from zupt_ros.core.so3 import euler_to_dcm

G = 9.80665


def _at_rest(roll, pitch, n, noise=0.0, seed=0, gravity=G):
    """n samples of a sensor at rest with the given roll/pitch (gyro 0)."""
    c_bn = euler_to_dcm(roll, pitch, 0.3)
    f = c_bn.T @ np.array([0.0, 0.0, -gravity])
    rng = np.random.default_rng(seed)
    return np.zeros((n, 3)), f + noise * rng.standard_normal((n, 3))


def test_a_full_rest_aligns_on_its_samples_and_levels_any_mounting():
    al = Aligner(rest_s=1.0, min_rest_s=0.03)
    gyro, accel = _at_rest(0.4, -0.7, 200)
    out = [al.update(k / 100.0, gyro[k], accel[k], True) for k in range(200)]
    k = next(i for i, r in enumerate(out) if r is not None)
    assert k == 100  # t = 1.0 s after the first stance sample
    rest = out[k]
    assert rest.full and rest.samples == 101
    roll, pitch = rest.roll_pitch_rad()
    assert roll == pytest.approx(0.4, abs=1e-12) and pitch == pytest.approx(-0.7, abs=1e-12)
    assert rest.gravity_m_s2 == pytest.approx(G)


def test_a_short_stance_aligns_when_it_ends_and_a_too_short_one_does_not():
    al = Aligner(rest_s=1.0, min_rest_s=0.03)
    gyro, accel = _at_rest(0.1, 0.2, 10)
    for k in range(3):  # 0.02 s of stance: too short
        assert al.update(k / 100.0, gyro[k], accel[k], True) is None
    assert al.update(0.03, gyro[0], accel[0], False) is None
    for k in range(5):  # 0.04 s of stance
        assert al.update(1.0 + k / 100.0, gyro[k], accel[k], True) is None
    rest = al.update(1.05, gyro[0], accel[0], False)
    assert rest is not None and not rest.full and rest.samples == 5


@pytest.mark.parametrize("g_seen", [8.9, 10.7])
def test_an_implausible_gravity_is_refused_and_counted(g_seen):
    al = Aligner(rest_s=0.5, min_rest_s=0.03)
    gyro, accel = _at_rest(0.0, 0.1, 60, gravity=g_seen)
    assert all(al.update(k / 100.0, gyro[k], accel[k], True) is None for k in range(60))
    assert al.refusals["gravity_implausible"] == 1
    # a step ends the stance: its last 0.09 s are a second (short) implausible rest
    assert al.update(0.6, gyro[0], accel[0], False) is None
    assert al.refusals["gravity_implausible"] == 2
    gyro, accel = _at_rest(0.0, 0.1, 60)
    out = [al.update(1.0 + k / 100.0, gyro[k], accel[k], True) for k in range(60)]
    assert any(r is not None for r in out)
    assert al.refusals["gravity_implausible"] == 2


def test_the_navigator_counts_refused_rests_and_waits_for_a_plausible_one():
    nav = Navigator(NavConfig(), rate_hz=100.0)
    gyro, accel = _at_rest(0.0, 0.0, 150, gravity=8.9)  # still stance for the detector
    t = np.arange(150) / 100.0
    res = nav.run(t, gyro, accel)
    assert not res.aligned.any() and nav.aligner.refusals["gravity_implausible"] >= 1
    gyro, accel = _at_rest(0.0, 0.0, 150)
    res = nav.run(1.5 + t, gyro, accel)
    assert res.aligned[-1]


def test_the_tilt_sigma_covers_the_motion_of_a_short_stance():
    al = Aligner(rest_s=1.0, min_rest_s=0.03)
    gyro, accel = _at_rest(0.0, 0.0, 20, noise=0.5, seed=3)  # a foot still rocking
    for k in range(20):
        al.update(k / 200.0, gyro[k], accel[k], True)
    rest = al.update(0.1, gyro[0], accel[0], False)
    vrw = units.vrw_mg_per_sqrt_hz_to_m_s_per_sqrt_s(1.0)
    white = vrw * math.sqrt(200.0) / (G * math.sqrt(20))
    sigma = rest.tilt_sigma_rad(vrw, 200.0)
    assert sigma > 3 * white
    assert sigma == pytest.approx(0.5 * math.sqrt(3) / G, rel=0.35)  # rms |f - mean f| / g
    # the tilt error the stance mean actually makes is inside 3 sigma
    roll, pitch = rest.roll_pitch_rad()
    assert math.hypot(roll, pitch) < 3 * sigma


def test_reset_forgets_the_collected_samples():
    al = Aligner(rest_s=0.1, min_rest_s=0.03)
    gyro, accel = _at_rest(0.0, 0.0, 20)
    for k in range(8):
        al.update(k / 100.0, gyro[k], accel[k], True)
    al.reset()
    out = [al.update(1.0 + k / 100.0, gyro[k], accel[k], True) for k in range(10)]
    assert out[-1] is None  # 0.09 s since the reset: not yet rest_s
    assert al.update(1.1, gyro[0], accel[0], True).samples == 11


NOISE = ImuNoise(units.arw_deg_per_sqrt_h_to_rad_per_sqrt_s(0.5),
                 units.vrw_mg_per_sqrt_hz_to_m_s_per_sqrt_s(0.2))


@pytest.mark.parametrize("gait", ["walk", "jog", "run"])
def test_a_recording_that_starts_in_motion_aligns_at_its_first_stance_and_navigates(gait):
    w = simulate_walk(30, rate_hz=200.0, gait=gait, noise=NOISE, seed=4, start_in_motion=True,
                      mounting_rpy_rad=(0.1, -0.2, 0.0))
    nav = Navigator(NavConfig())
    res = nav.run(w.t_s, w.gyro_rad_s, w.accel_m_s2)
    first = int(np.argmax(res.aligned))
    assert res.aligned[first:].all()
    detected = int(np.argmax(res.stance))
    assert first > detected  # at the end of the first detected stance that is long enough
    assert w.t_s[first] - w.t_s[0] < 2.5  # within the first strides
    est = res.position[first:, :2]
    truth = w.position_m[first:, :2] - w.position_m[first, :2]
    err = np.hypot(*(est - truth).T)
    assert err[-1] < 0.01 * w.distance_m()


def test_a_start_in_motion_aligns_through_the_real_replay_path(tmp_path):
    from zupt_ros.cli.replay import replay_bag
    from zupt_ros.io import bagio

    w = simulate_walk(12, rate_hz=200.0, gait="jog", noise=NOISE, seed=5, start_in_motion=True)
    bag = tmp_path / "jog"
    bagio.write_walk_bag(w, bag, tmp_path / "truth.csv", stamp_offset_s=1000.0)
    out = tmp_path / "out"
    out.mkdir()
    res = replay_bag(bag, out, NavConfig(), keep_arrays=True, write_report=False)
    aligned = res.arrays["aligned"]
    assert aligned.any() and res.summary["alignment_refusals"] == {"gravity_implausible": 0}
    first = int(np.argmax(aligned))
    assert w.t_s[first] - w.t_s[0] < 2.5
    assert res.summary["strides"] >= 10
