"""detectors: causal sliding-window stance detection, identical in batch and streaming.

Specification:
- every statistic (SHOE/GLRT, ARE, MV, MAG, adaptive) gives the same decisions sample by sample
  through the ring buffer as vectorised over a recording (bit-identical statistics);
- with ONE default configuration each detector agrees with the true stance on >= 95 % of samples
  of simulated walks at 100, 200 and 400 Hz (straight and loop, noisy, tilted mounting);
- minimum swing/stance durations hold.
"""

import dataclasses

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
from zupt_ros.core.sim import ImuNoise, simulate_walk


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
