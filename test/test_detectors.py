"""detectors: causal sliding-window stance detection, identical in batch and streaming.

Specification:
- every statistic (footfall, SHOE/GLRT, ARE, MV, MAG, adaptive) gives the same decisions sample
  by sample through the ring buffer as vectorised over a recording (bit-identical statistics);
- with ONE default configuration each detector agrees with the true stance on >= 95 % of samples
  of simulated walks at 100, 200 and 400 Hz (straight and loop, noisy, tilted mounting);
- the footfall detector (the default) finds >= 95 % of the footfalls of simulated walks, fast
  walks, jogs and runs (impacts, a foot still rolling at stance; with and without an initial
  rest; 100-400 Hz; several seeds) once it has seen 1.5 default stride periods (1.8 s) of the
  gait, where SHOE with its fixed threshold finds under half of a jog's or run's; it never
  declares stance while the foot moves faster than 0.1 m/s, nor for a hovering foot or slow
  motion with hard impacts;
- minimum swing/stance durations hold.
"""

import dataclasses
import math

import numpy as np
import pytest

from zupt_ros import NavConfig
from zupt_ros.core import units
from zupt_ros.core.detectors import (
    DETECTOR_TYPES,
    DetectorParams,
    DurationFilter,
    StreamingDetector,
    detect_batch,
    statistic_batch,
)
from zupt_ros.core.sim import GAITS, ImuNoise, simulate_walk


def _noisy_walk(rate_hz, path="straight", seed=0, seconds=30):
    # a typical MEMS foot IMU: ARW 0.5 deg/sqrt(h), VRW 0.2 mg/sqrt(Hz)
    noise = ImuNoise(units.arw_deg_per_sqrt_h_to_rad_per_sqrt_s(0.5),
                     units.vrw_mg_per_sqrt_hz_to_m_s_per_sqrt_s(0.2))
    return simulate_walk(seconds, rate_hz=rate_hz, noise=noise, path=path, seed=seed,
                         mounting_rpy_rad=(0.05, -0.08, 0.0))


def _params(kind, rate_hz):
    return NavConfig().replace(**{"detector.type": kind}).detector.to_params(rate_hz, 9.80665)


@pytest.mark.parametrize("kind", DETECTOR_TYPES)
def test_streaming_and_batch_decisions_are_identical(kind):
    w = _noisy_walk(200.0, path="loop", seed=3, seconds=20)
    p = _params(kind, 200.0)
    batch, stat = detect_batch(w.gyro_rad_s, w.accel_m_s2, p)
    det = StreamingDetector(p)
    stream, stream_stat = [], []
    for g, a in zip(w.gyro_rad_s, w.accel_m_s2, strict=True):
        stream.append(det.update(g, a))
        stream_stat.append(det.last_statistic)
    assert np.array_equal(batch, np.array(stream))
    assert np.array_equal(stat, np.array(stream_stat))  # bit for bit, not just close


@pytest.mark.parametrize("rate_hz", [100.0, 200.0, 400.0])
@pytest.mark.parametrize("kind", DETECTOR_TYPES)
def test_default_configuration_finds_the_true_stance(kind, rate_hz):
    for path, seed in (("straight", 11), ("loop", 12)):
        w = _noisy_walk(rate_hz, path=path, seed=seed)
        stance, _ = detect_batch(w.gyro_rad_s, w.accel_m_s2, _params(kind, rate_hz))
        agreement = float(np.mean(stance == w.stance))
        assert agreement >= 0.95, f"{kind} at {rate_hz} Hz on {path}: {agreement:.3f}"


def test_rest_is_stance_and_motion_is_not():
    w = _noisy_walk(100.0)
    stance, stat = detect_batch(w.gyro_rad_s, w.accel_m_s2, _params("shoe", 100.0))
    first_rest = w.t_s < 1.9
    assert stance[first_rest][2:].all()
    mid_swing = ~w.stance & (np.convolve(~w.stance, np.ones(11), "same") == 11)
    assert not stance[mid_swing].any()
    assert stat[mid_swing].min() > 10 * stat[first_rest].max()


def test_statistics_scale_as_documented():
    """ARE is mean |w|^2 / sigma_w^2 over the window; MAG is mean (|a| - g)^2 / sigma_a^2."""
    n = 10
    gyro = np.tile([0.01, 0.0, 0.0], (n, 1))
    accel = np.tile([0.0, 0.0, -9.90665], (n, 1))
    p = DetectorParams(type="are", window_samples=4, gyro_sigma_rad_s=0.01)
    assert np.allclose(statistic_batch(gyro, accel, p), 1.0)
    p = dataclasses.replace(p, type="mag", accel_sigma_m_s2=0.1)
    assert np.allclose(statistic_batch(gyro, accel, p), 1.0)
    p = dataclasses.replace(p, type="mv")
    assert np.allclose(statistic_batch(gyro, accel, p), 0.0, atol=1e-8)


def test_minimum_swing_blocks_an_early_stance_and_minimum_stance_delays_onset():
    f = DurationFilter(min_stance_samples=3, min_swing_samples=4)
    raw = [True] * 5 + [False] + [True] * 8
    out = [f.update(r) for r in raw]
    assert out[:5] == [False, False, True, True, True]  # 3 raw samples needed
    assert out[5] is False
    # after the swing sample, stance may not start before 4 swing samples have passed
    assert out[6:9] == [False, False, False]
    assert out[9:] == [True] * 5


def test_unknown_type_and_empty_window_are_refused():
    with pytest.raises(ValueError, match="unknown detector type"):
        DetectorParams(type="psychic")
    with pytest.raises(ValueError, match="at least one sample"):
        DetectorParams(window_samples=0)


@pytest.mark.parametrize("kind", ["shoe", "adaptive"])
def test_blocks_of_any_size_continue_the_stream_exactly(kind):
    w = _noisy_walk(100.0, path="loop", seed=4, seconds=15)
    p = _params(kind, 100.0)
    whole, stat = detect_batch(w.gyro_rad_s, w.accel_m_s2, p)
    det = StreamingDetector(p)
    parts = [np.array([det.update(w.gyro_rad_s[0], w.accel_m_s2[0])])]  # one single sample
    cuts = [1, 2, 5, 300, 301, 900, len(w.t_s)]
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        parts.append(det.update_batch(w.gyro_rad_s[a:b], w.accel_m_s2[a:b])[0])
    assert np.array_equal(np.concatenate(parts), whole)
    assert det.last_statistic == stat[-1]


def test_a_flicker_inside_stance_does_not_lock_out_the_zupt():
    f = DurationFilter(min_stance_samples=1, min_swing_samples=10, max_flicker_samples=2)
    raw = [True] * 4 + [False] * 2 + [True] * 4 + [False] * 3 + [True] * 12
    out = [f.update(r) for r in raw]
    assert out[6:10] == [True] * 4  # a 2-sample flicker: stance resumes at once
    # a 3-sample swing (from sample 10) is real: no stance until 10 samples after it began
    assert out[13:20] == [False] * 7 and out[20:] == [True] * 5


# ---------------------------------------------------------------------------------------------
# The footfall detector on every gait

LEARNING_S = 1.5 * 1.2  # 1.5 default stride periods: the floor memory is not full before


def _footfalls(walk, after_s):
    """(start, end) sample ranges of the true stances that follow a swing and begin after
    ``after_s`` (s from the first sample)."""
    s = walk.stance.astype(int)
    d = np.diff(np.r_[0, s, 0])
    on, off = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    keep = (walk.t_s[on] - walk.t_s[0] >= after_s) & (on > 0)
    if walk.stance[0]:
        keep[0] = False  # the initial rest is not a footfall
    return list(zip(on[keep], off[keep], strict=True))


def _gait_walk(gait, rate_hz, seed, start_in_motion):
    return simulate_walk(30, rate_hz=rate_hz, gait=gait, seed=seed,
                         start_in_motion=start_in_motion, mounting_rpy_rad=(0.05, -0.08, 0.3),
                         noise=ImuNoise(units.arw_deg_per_sqrt_h_to_rad_per_sqrt_s(0.5),
                                        units.vrw_mg_per_sqrt_hz_to_m_s_per_sqrt_s(0.2)))


@pytest.mark.parametrize("gait", sorted(GAITS))
def test_footfall_detector_finds_the_footfalls_of_every_gait(gait):
    for rate_hz, seed, in_motion in ((100.0, 1, False), (200.0, 2, True), (400.0, 3, False),
                                     (200.0, 4, False), (100.0, 5, True)):
        w = _gait_walk(gait, rate_hz, seed, in_motion)
        stance, _ = detect_batch(w.gyro_rad_s, w.accel_m_s2, _params("footfall", rate_hz))
        start = 0.0 if in_motion else 2.0
        falls = _footfalls(w, start + LEARNING_S)
        assert len(falls) >= 25
        recall = np.mean([stance[a:b].any() for a, b in falls])
        assert recall >= 0.95, f"{gait} {rate_hz} Hz seed {seed}: recall {recall:.3f}"
        # enough ZUPT samples per footfall, not just one
        assert np.mean([stance[a:b].mean() for a, b in falls]) > 0.5


@pytest.mark.parametrize("gait", ["jog", "run"])
def test_a_fixed_shoe_threshold_misses_jogs_and_runs(gait):
    """What the footfall detector is for: the floor of a running footfall is far above SHOE's
    fixed threshold."""
    w = _gait_walk(gait, 200.0, 1, False)
    stance, _ = detect_batch(w.gyro_rad_s, w.accel_m_s2, _params("shoe", 200.0))
    falls = _footfalls(w, 2.0 + LEARNING_S)
    assert np.mean([stance[a:b].any() for a, b in falls]) < 0.5


def test_walking_footfalls_are_found_from_the_first_one():
    """Walking floors are under the absolute floor: nothing to learn."""
    w = _gait_walk("walk", 100.0, 6, True)
    stance, _ = detect_batch(w.gyro_rad_s, w.accel_m_s2, _params("footfall", 100.0))
    assert all(stance[a:b].any() for a, b in _footfalls(w, 0.0))


@pytest.mark.parametrize("gait", sorted(GAITS))
def test_footfall_detector_never_zupts_a_moving_foot(gait):
    for rate_hz, seed, in_motion in ((100.0, 1, True), (200.0, 2, False), (400.0, 3, True)):
        w = _gait_walk(gait, rate_hz, seed, in_motion)
        stance, _ = detect_batch(w.gyro_rad_s, w.accel_m_s2, _params("footfall", rate_hz))
        speed = np.linalg.norm(w.velocity_mps, axis=1)
        assert not (stance & (speed > 0.1)).any(), f"{gait} {rate_hz} Hz"


def _hovering_foot(rate_hz, seconds, impacts_m_s2=0.0, seed=0):
    """Statistic inputs of a foot held in the air and moved slowly: it turns at 25 deg/s about
    a slowly wandering horizontal axis (never slower), accelerates by up to 1 m/s^2, with
    optional 20 ms ground taps of ``impacts_m_s2`` every 0.9 s (slow motion with hard impacts).
    """
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * rate_hz)) / rate_hz
    phase = 2 * np.pi * 0.2 * t
    rate = np.radians(25.0)
    gyro = np.stack([rate * np.cos(phase), rate * np.sin(phase), 0.2 * rate * np.sin(3 * phase)],
                    axis=1)
    accel = np.zeros((t.size, 3))
    accel[:, 2] = -9.80665
    accel[:, 0] += np.sin(2 * np.pi * 0.7 * t)
    accel[:, 1] += 0.5 * np.cos(2 * np.pi * 0.4 * t)
    if impacts_m_s2:
        tap = (t % 0.9) < 0.02
        accel[tap, 2] -= impacts_m_s2 * np.sin(np.pi * (t[tap] % 0.9) / 0.02)
    gyro += rng.standard_normal(gyro.shape) * 0.002
    accel += rng.standard_normal(accel.shape) * 0.01
    return gyro, accel


@pytest.mark.parametrize("impacts_m_s2", [0.0, 80.0])
def test_a_hovering_foot_or_slow_motion_with_hard_impacts_is_never_stance(impacts_m_s2):
    for rate_hz in (100.0, 200.0):
        gyro, accel = _hovering_foot(rate_hz, 20.0, impacts_m_s2)
        stance, _ = detect_batch(gyro, accel, _params("footfall", rate_hz))
        assert not stance.any()
        # ... also right after a walk, while the walk's floors are still remembered
        w = _gait_walk("walk", rate_hz, 7, False)
        moving = w.t_s < w.t_s[-1] - 1.2  # up to the last stride's swing
        g = np.vstack([w.gyro_rad_s[moving], gyro])
        a = np.vstack([w.accel_m_s2[moving], accel])
        stance, _ = detect_batch(g, a, _params("footfall", rate_hz))
        assert not stance[moving.sum() + 2:].any()


def test_a_quiet_stand_is_stance_at_once_and_after_running():
    rate_hz = 200.0
    w = _gait_walk("run", rate_hz, 8, False)
    stance, _ = detect_batch(w.gyro_rad_s, w.accel_m_s2, _params("footfall", rate_hz))
    initial = w.t_s < 1.95
    final = w.t_s > w.t_s[-1] - 0.9
    assert stance[initial][2:].all() and stance[final].all()


def test_footfall_blocks_of_any_size_continue_the_stream_exactly():
    w = _gait_walk("jog", 200.0, 9, True)
    p = _params("footfall", 200.0)
    whole, stat = detect_batch(w.gyro_rad_s, w.accel_m_s2, p)
    det = StreamingDetector(p)
    parts = [np.array([det.update(w.gyro_rad_s[0], w.accel_m_s2[0])])]
    cuts = [1, 2, 7, 350, 351, 1300, 2100, len(w.t_s)]
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        parts.append(det.update_batch(w.gyro_rad_s[a:b], w.accel_m_s2[a:b])[0])
    assert np.array_equal(np.concatenate(parts), whole)
    stream = StreamingDetector(p)
    assert np.array_equal([stream.update(g, a) for g, a in zip(
        w.gyro_rad_s, w.accel_m_s2, strict=True)], whole)


def test_the_stride_period_is_estimated_online():
    """The floor horizon is 1.5 stride periods of the gait, measured from the stance onsets."""
    for gait in ("walk", "run"):
        w = _gait_walk(gait, 200.0, 10, False)
        det = StreamingDetector(_params("footfall", 200.0))
        det.update_batch(w.gyro_rad_s, w.accel_m_s2)
        assert det.footfall.period == pytest.approx(GAITS[gait].stride_period_s * 200, abs=2)
        assert det.footfall.horizon == round(1.5 * det.footfall.period)


@pytest.mark.parametrize("clip_deg_s", [500.0, 800.0])
def test_footfalls_are_found_on_a_run_whose_gyro_clips(clip_deg_s):
    """Clipping flattens the swing peak (the ceiling's reference), not the footfall."""
    w = simulate_walk(30, rate_hz=200.0, gait="run", seed=11, mounting_rpy_rad=(0.05, -0.1, 0.0),
                      gyro_range_rad_s=math.radians(clip_deg_s),
                      noise=ImuNoise(units.arw_deg_per_sqrt_h_to_rad_per_sqrt_s(0.5),
                                     units.vrw_mg_per_sqrt_hz_to_m_s_per_sqrt_s(0.2)))
    stance, _ = detect_batch(w.gyro_rad_s, w.accel_m_s2, _params("footfall", 200.0))
    falls = _footfalls(w, 2.0 + LEARNING_S)
    assert np.mean([stance[a:b].any() for a, b in falls]) >= 0.95
    speed = np.linalg.norm(w.velocity_mps, axis=1)
    assert not (stance & (speed > 0.1)).any()


def test_after_a_stand_the_gait_is_learned_anew():
    """Run, stand 2 s, run again: the stand's floor (and its onset) is forgotten when it ends,
    so the second run's footfalls are found once it has been seen for 1.8 s."""
    a = _gait_walk("run", 200.0, 12, False)
    b = _gait_walk("run", 200.0, 13, False)
    gyro = np.vstack([a.gyro_rad_s, b.gyro_rad_s])
    accel = np.vstack([a.accel_m_s2, b.accel_m_s2])
    stance, _ = detect_batch(gyro, accel, _params("footfall", 200.0))
    second = stance[len(a.t_s):]
    falls = _footfalls(b, 2.0 + LEARNING_S)
    assert np.mean([second[a_:b_].any() for a_, b_ in falls]) >= 0.95
    assert second[: int(1.9 * 200)].all()  # the stand itself (after a's final rest) is stance
