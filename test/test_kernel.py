"""Specification of `zupt_ros.core.kernel` (the compiled filter loop of `Navigator.run`).

- ``kernel.BACKEND`` is ``"c"`` when the extension is built, ``"python"`` otherwise or with
  ``ZUPT_ROS_KERNEL=python`` (then ``kernel.REASON`` says so);
- on the same inputs both backends give the same positions, velocities, attitudes, gyro biases,
  covariances (blocks, and the full matrix when kept), filter and analytic sigmas to 1e-9 of
  each field's magnitude, and identical stance, alignment and acceptance rows: a simulated walk
  (15-state invariant default, 15-state standard, the paper's 9 states, with ZARU), a simulated
  clipped run (Python repairs the peaks, the kernel navigates between them), a jog whose ZUPTs
  exceed the innovation gate (the kernel hands each such sample to Python, which books it, and
  carries the booked heading kicks on), a clipped run whose touchdowns exceed the gate (the
  stride's clip heading kept, booked or dropped alike), a run whose swings hold stance samples
  the tilt test refuses (`zupt.max_tilt_change_deg`), a walk with a gap (re-alignment in
  Python), real recordings from test/data, a run in chunks, a run given the stance velocity
  the ZUPT measures (``stance_velocity_mps``: in the kernel for the standard formulation,
  handed to the Python step for the invariant one);
- the footfall detector's batch decisions in the kernel (`kernel.footfall_decide`) are those of
  the Python loop, and leave the detector in the same state, whatever the chunking;
- the per-row filter and analytic sigmas in the kernel (`kernel.row_sigmas`) are those of the
  numpy rows (`Navigator._sigmas_rows`) bit for bit;
- the input gate's gyro clip flags from the learnt ceilings in the kernel (`kernel.ceiling_flags`)
  are those of the Python loop and leave the ceilings in the same state: real flat tops, clipped
  simulated runs, a ceiling refuted on its axis or by another, with and without the shared full
  scale, with a wider band below a learnt ceiling, in any chunking, mixed with single samples
  (`InputGate.check`);
- with the kernel most samples of a walk are navigated by it (`Navigator.kernel_samples`);
- the kernel follows the Python filter: a change to the code it mirrors (`kernel.MIRRORED`,
  comments and docstrings aside) turns it off (`kernel.REASON`) and fails a test here;
- `NavResult` holds only what it returns: its arrays own their memory (no view of a larger
  per-sample covariance block), with the full covariance only on request.
"""

import math
import os
import subprocess
import sys

import numpy as np
import pytest

from zupt_ros import NavConfig, Navigator
from zupt_ros.core import kernel
from zupt_ros.core.detectors import StreamingDetector
from zupt_ros.core.sim import ImuNoise, simulate_walk

needs_c = pytest.mark.skipif(kernel.BACKEND != "c",
                             reason=f"compiled kernel not in use: {kernel.REASON}")
FIELDS = ("position", "velocity", "attitude", "gyro_bias", "position_covariance",
          "velocity_covariance", "attitude_covariance", "sigma_par", "sigma_perp",
          "sigma_par_analytic", "sigma_perp_analytic", "walking_direction_ne")
EXACT = ("stance", "aligned", "accepted", "clipped_gyro")
NOISE = ImuNoise(math.radians(0.5) / 60.0, 0.2e-3 * 9.80665)


def _both(monkeypatch, cfg, t, gyro, accel, chunks=1, **kw):
    """(python result, c result, c navigator) of `Navigator.run` on the same inputs."""
    out = {}
    for backend in ("python", "c"):
        monkeypatch.setattr(kernel, "BACKEND", backend)
        monkeypatch.setattr(kernel, "FOOTFALL_BACKEND", backend)
        monkeypatch.setattr(kernel, "CEILING_BACKEND", backend)
        monkeypatch.setattr(kernel, "SIGMAS_BACKEND", backend)
        monkeypatch.setattr(kernel, "STRAPDOWN_BACKEND", backend)
        nav = Navigator(cfg)
        parts = [nav.run(t[a:b], gyro[a:b], accel[a:b], **kw)
                 for a, b in _edges(len(t), chunks)]
        out[backend] = (parts, nav)
    return out["python"][0], out["c"][0], out["c"][1]


def _edges(n, chunks):
    cuts = np.linspace(0, n, chunks + 1).astype(int).tolist()
    return list(zip(cuts[:-1], cuts[1:], strict=True))


def _assert_same(py_parts, c_parts, full=False):
    for py, c in zip(py_parts, c_parts, strict=True):
        fields = FIELDS + (("covariance",) if full else ())
        for name in fields:
            a, b = getattr(py, name), getattr(c, name)
            assert a.shape == b.shape, name
            assert np.array_equal(np.isnan(a), np.isnan(b)), name
            scale = max(float(np.nanmax(np.abs(a))) if a.size else 0.0, 1e-300)
            diff = float(np.nanmax(np.abs(a - b))) if a.size else 0.0
            assert diff <= 1e-9 * scale, f"{name}: {diff:.3g} of {scale:.3g}"
        for name in EXACT:
            assert np.array_equal(getattr(py, name), getattr(c, name)), name


def _walk(seconds=60.0, rate_hz=100.0, **kw):
    cfg = NavConfig()
    kw.setdefault("noise", ImuNoise(cfg.imu.arw_rad_per_sqrt_s, cfg.imu.vrw_m_s_per_sqrt_s))
    return simulate_walk(seconds, rate_hz=rate_hz, path="loop", seed=1, **kw)


def test_the_backend_is_c_when_built_and_the_environment_variable_forces_python():
    assert kernel.BACKEND in ("c", "python")
    assert (kernel.BACKEND == "c") == kernel.available()
    assert (kernel.REASON == "") == (kernel.BACKEND == "c")
    env = {**os.environ, "ZUPT_ROS_KERNEL": "python"}
    code = ("from zupt_ros.core import kernel; "
            "print(kernel.BACKEND, kernel.FOOTFALL_BACKEND, kernel.STRAPDOWN_BACKEND, "
            "kernel.REASON)")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, check=True).stdout.split()
    assert out == ["python", "python", "python", "ZUPT_ROS_KERNEL=python"]


@needs_c
@pytest.mark.parametrize(("states", "formulation", "zaru"), [
    (15, "invariant", False), (15, "standard", False), (9, "standard", False),
    (15, "invariant", True)])
def test_both_backends_agree_on_a_simulated_walk(monkeypatch, states, formulation, zaru):
    w = _walk()
    cfg = NavConfig().replace(**{"filter.states": states, "filter.formulation": formulation,
                                 "zupt.zaru": zaru})
    py, c, nav = _both(monkeypatch, cfg, w.t_s, w.gyro_rad_s, w.accel_m_s2)
    _assert_same(py, c)
    assert nav.kernel_samples > 0.9 * len(w.t_s)
    assert c[0].aligned.mean() > 0.9


@needs_c
def test_both_backends_agree_with_the_full_covariance_and_in_chunks(monkeypatch):
    w = _walk(30.0)
    py, c, _ = _both(monkeypatch, NavConfig(), w.t_s, w.gyro_rad_s, w.accel_m_s2, chunks=5,
                     keep_full_covariance=True)
    _assert_same(py, c, full=True)
    assert c[0].covariance.shape == (len(c[0]), 15, 15)


@needs_c
@pytest.mark.parametrize(("gait", "clip_deg_s"), [("jog", 800.0), ("run", 1000.0)])
def test_both_backends_agree_on_a_clipped_run(monkeypatch, gait, clip_deg_s):
    w = simulate_walk(30.0, rate_hz=200.0, gait=gait, noise=NOISE, seed=1,
                      gyro_range_rad_s=math.radians(clip_deg_s),
                      mounting_rpy_rad=(0.05, -0.1, 0.0))
    py, c, nav = _both(monkeypatch, NavConfig(), w.t_s, w.gyro_rad_s, w.accel_m_s2)
    _assert_same(py, c)
    assert c[0].clipped_gyro.any(axis=1).mean() > 0.02  # Python repaired peaks ...
    assert nav.repair.rebuilt > 10
    assert nav.kernel_samples > 0.5 * len(w.t_s)  # ... and the kernel navigated between


@needs_c
def test_both_backends_agree_when_the_tilt_test_refuses_zupts(monkeypatch):
    """A run given a stance sample in the middle of every swing (the foot pitched ~60 deg from
    its last footfall): both backends refuse the same ZUPTs (`Navigator.tilt_rejections`)."""
    w = simulate_walk(20.0, rate_hz=200.0, gait="run", noise=NOISE, seed=2)
    down = w.attitude_dcm[:, 2, :]
    mask = w.stance.copy()
    ends = np.flatnonzero(w.stance[:-1] & ~w.stance[1:])
    for e in ends[:-1]:
        k = e + 1 + int(np.argmin(down[e + 1:e + 100] @ down[e]))
        mask[k] = True
    py, c, nav = _both(monkeypatch, NavConfig(), w.t_s, w.gyro_rad_s, w.accel_m_s2,
                       stance=mask)
    _assert_same(py, c)
    assert nav.tilt_rejections >= len(ends) - 2
    assert nav.kernel_samples > 0.9 * len(w.t_s)


@needs_c
@pytest.mark.parametrize("formulation", ["invariant", "standard"])
def test_both_backends_agree_when_the_innovation_gate_fires(monkeypatch, formulation):
    """A jog whose accelerometer saturates at 4 g at impact, the gyro unclipped: stances begin
    with velocity errors the model cannot explain, their ZUPTs exceed ``zupt.innovation_gate``.
    Only the Python step books them (`ZuptEkf.gated_zupts`, heading kicks), so a count on the
    kernel's navigator shows the kernel stopped before each; between them it navigates, growing
    the kicks' consider term (`ZuptEkf._grow_kick_cov`)."""
    w = simulate_walk(30.0, rate_hz=200.0, gait="jog", noise=NOISE, seed=1,
                      accel_range_m_s2=4.0 * 9.80665, mounting_rpy_rad=(0.05, -0.1, 0.0))
    cfg = NavConfig().replace(**{"filter.formulation": formulation})
    assert cfg.zupt.innovation_gate > 0.0 and cfg.filter.states == 15
    py, c, nav = _both(monkeypatch, cfg, w.t_s, w.gyro_rad_s, w.accel_m_s2)
    _assert_same(py, c)
    assert not c[0].clipped_gyro.any()  # no sample went to Python for a clip
    assert nav.ekf.gated_zupts > 10
    assert nav.ekf.heading_kick_variance_rad2 > 0.0
    assert nav.kernel_samples > 0.9 * len(w.t_s)


#: `filter.clip_touchdown_max_ms` -> the kernel's least share of these clipped runs' samples: a
#: clipped swing waits in Python until its footfall (`clip_repair`), and its released samples go
#: through the kernel again (`Navigator._step_released`), with the touchdown fit or without.
KERNEL_SHARE = {0.0: 0.5, 800.0: 0.5}


@needs_c
@pytest.mark.parametrize("touchdown_ms", sorted(KERNEL_SHARE))
def test_both_backends_agree_when_clipped_strides_have_impossible_touchdowns(monkeypatch,
                                                                             touchdown_ms):
    """A run whose gyro clips at 800 deg/s and whose accelerometer saturates at 4 g: Python
    rebuilds the clips and keeps each stride's unknown clip heading (`ZuptEkf.
    add_body_rotation_noise`), books it at an impossible touchdown; the kernel, which
    navigates the consistent touchdowns, drops it there as Python does (a stale one would be
    booked at a later impossible touchdown and change the position covariance)."""
    w = simulate_walk(30.0, rate_hz=200.0, gait="run", noise=NOISE, seed=3,
                      gyro_range_rad_s=math.radians(800.0), accel_range_m_s2=4.0 * 9.80665,
                      mounting_rpy_rad=(0.05, -0.1, 0.0))
    cfg = NavConfig().replace(**{"filter.clip_touchdown_max_ms": touchdown_ms})
    py, c, nav = _both(monkeypatch, cfg, w.t_s, w.gyro_rad_s, w.accel_m_s2)
    _assert_same(py, c)
    assert nav.repair.rebuilt > 10 and nav.ekf.gated_zupts > 5
    assert (nav.repair.touchdown_fits > 10) == (touchdown_ms > 0.0)
    assert nav.kernel_samples > KERNEL_SHARE[touchdown_ms] * len(w.t_s)


@needs_c
def test_the_kernel_drops_a_strides_clip_heading_at_a_consistent_touchdown(monkeypatch):
    """A stride's clip heading left pending when the kernel takes over (a walk: every
    touchdown consistent, no clip) is dropped at the next stance's first ZUPT in the kernel as
    in Python, so no later impossible touchdown can book it."""
    w = _walk(20.0)
    half = len(w.t_s) // 2
    pending = {}
    for backend in ("python", "c"):
        monkeypatch.setattr(kernel, "BACKEND", backend)
        nav = Navigator(NavConfig())
        nav.run(w.t_s[:half], w.gyro_rad_s[:half], w.accel_m_s2[:half])
        nav.ekf._clip_heading_var = 0.3
        nav.run(w.t_s[half:half + 5], w.gyro_rad_s[half:half + 5], w.accel_m_s2[half:half + 5])
        kept = nav.ekf._clip_heading_var
        nav.run(w.t_s[half + 5:], w.gyro_rad_s[half + 5:], w.accel_m_s2[half + 5:])
        pending[backend] = (kept, nav.ekf._clip_heading_var, nav.kernel_samples)
    assert pending["python"][:2] == pending["c"][:2] == (0.3, 0.0)
    assert pending["c"][2] > 0.3 * len(w.t_s) and pending["python"][2] == 0


@needs_c
@pytest.mark.parametrize(("states", "formulation"), [
    (9, "standard"), (15, "standard"), (15, "invariant")])
def test_both_backends_agree_given_the_stance_velocity(monkeypatch, states, formulation):
    """The paper sweep's runs (bench/paper_figures.py): true stance, the foot velocity the ZUPT
    sees as white noise, every 7th row exactly zero (the plain ZUPT)."""
    w = _walk(40.0)
    rng = np.random.default_rng(4)
    svel = rng.standard_normal((len(w.t_s), 3)) * 0.01
    svel[::7] = 0.0
    cfg = NavConfig().replace(**{"filter.states": states, "filter.formulation": formulation,
                                 "zupt.correlation_s": 0.0})
    py, c, nav = _both(monkeypatch, cfg, w.t_s, w.gyro_rad_s, w.accel_m_s2, stance=w.stance,
                       stance_velocity_mps=svel)
    _assert_same(py, c)
    assert c[0].aligned.mean() > 0.9
    if formulation == "standard":
        assert nav.kernel_samples > 0.9 * len(w.t_s)


@needs_c
def test_both_backends_agree_across_a_gap_and_rejected_rows(monkeypatch):
    w = _walk(60.0)
    keep = np.ones(len(w.t_s), dtype=bool)
    keep[3000:3050] = False  # a 0.5 s gap: pause, re-align at the next rest
    t, gyro, accel = w.t_s[keep], w.gyro_rad_s[keep].copy(), w.accel_m_s2[keep]
    gyro[2000] = np.nan  # a rejected row inside a kernel run
    py, c, nav = _both(monkeypatch, NavConfig(), t, gyro, accel)
    _assert_same(py, c)
    assert nav.gaps == 1 and not c[0].accepted[2000]


@needs_c
@pytest.mark.parametrize(("preset", "path"), [
    ("xio", "xio-gait-tracking/short_walk.csv"),
    ("koroglu_running", "koroglu-running/SensorConnectData_51_GDLBIO.mat"),
    ("umn", "umn-dual-foot-mocap/imuMeasRight.csv")])
def test_both_backends_agree_on_real_recordings(monkeypatch, data_dir, preset, path):
    from zupt_ros.io.datasets import load_preset

    rec = load_preset(preset, data_dir / path)
    py, c, nav = _both(monkeypatch, NavConfig(), rec.t_s, rec.gyro_rad_s, rec.accel_m_s2)
    _assert_same(py, c)
    assert nav.kernel_samples > 0.5 * len(rec.t_s)


def test_the_result_owns_its_arrays_and_keeps_the_full_covariance_only_on_request():
    w = _walk(20.0)
    res = Navigator(NavConfig()).run(w.t_s, w.gyro_rad_s, w.accel_m_s2)
    for name in ("position", "velocity", "attitude", "gyro_bias", "position_covariance",
                 "velocity_covariance", "attitude_covariance", "sigma_par",
                 "sigma_perp_analytic", "walking_direction_ne"):
        arr = getattr(res, name)
        assert arr.base is None and arr.flags.c_contiguous, name  # not a view of more
    assert not hasattr(res, "covariance")


def test_the_kernel_mirrors_the_current_python_filter():
    """A change to the code the kernel mirrors (`kernel.MIRRORED`) turns it off until
    _kernel.c follows: this fails then, so the change cannot go unnoticed."""
    assert kernel.reference_fingerprint() == kernel.REFERENCE_FINGERPRINT, kernel.REASON
    assert (kernel.reference_fingerprint(kernel.MIRRORED_FOOTFALL)
            == kernel.FOOTFALL_FINGERPRINT), "detectors.py changed: _kernel.c must follow"
    assert (kernel.reference_fingerprint(kernel.MIRRORED_CEILING)
            == kernel.CEILING_FINGERPRINT), "input_gate.py changed: _kernel.c must follow"
    assert (kernel.reference_fingerprint(kernel.MIRRORED_SIGMAS)
            == kernel.SIGMAS_FINGERPRINT), "the row sigmas changed: _kernel.c must follow"
    assert (kernel.reference_fingerprint(kernel.MIRRORED_STRAPDOWN)
            == kernel.STRAPDOWN_FINGERPRINT), "the fit's strapdown changed: _kernel.c must follow"


@needs_c
@pytest.mark.parametrize(("states", "zaru"), [(15, False), (15, True), (9, False)])
def test_row_sigmas_in_the_kernel_equal_the_numpy_rows_bit_for_bit(monkeypatch, states, zaru):
    """`kernel.row_sigmas` against `Navigator._sigmas_rows`: rows before alignment (NaN), a
    gap (re-alignment), rejected rows, gait estimates changing along the walk, with and without
    the vertical gyro bias term (15 states without ZARU), in chunks."""
    assert kernel.SIGMAS_BACKEND == "c"
    w = _walk(90.0)
    keep = np.ones(len(w.t_s), dtype=bool)
    keep[4000:4050] = False
    t, gyro, accel = w.t_s[keep], w.gyro_rad_s[keep].copy(), w.accel_m_s2[keep]
    gyro[2000:2003] = np.nan
    cfg = NavConfig().replace(**{"filter.states": states, "zupt.zaru": zaru})
    out = {}
    for backend in ("python", "c"):
        monkeypatch.setattr(kernel, "SIGMAS_BACKEND", backend)
        nav = Navigator(cfg)
        out[backend] = [nav.run(t[a:b], gyro[a:b], accel[a:b]) for a, b in _edges(len(t), 3)]
    for py, c in zip(out["python"], out["c"], strict=True):
        for name in ("sigma_par", "sigma_perp", "sigma_par_analytic", "sigma_perp_analytic",
                     "walking_direction_ne"):
            assert np.array_equal(getattr(py, name), getattr(c, name), equal_nan=True), name
    first = out["c"][0]
    assert np.isnan(first.sigma_par[~first.aligned]).all() and (~first.aligned).any()
    assert np.isfinite(out["c"][-1].sigma_perp_analytic[-100:]).all()


def _python_strapdown(ekf, t_last, max_gap_s, t, gyros, accels, first, last):
    """`Navigator._strapdown_velocities`' Python path past its navigating test."""
    dts = [t[0] - t_last] + [b - a for a, b in zip(t[:-1], t[1:], strict=True)]
    if not all(0.0 < dt <= max_gap_s for dt in dts):
        return None
    return ekf.strapdown_velocities(dts, gyros, accels, first, last)


def _assert_velocities_equal(got, want):
    assert len(got) == len(want) and len(want) % 3 == 0
    scale = max([abs(v) for v in want] + [1.0])
    assert max([abs(a - b) for a, b in zip(got, want, strict=True)] + [0.0]) <= 1e-12 * scale


def _filter():
    from zupt_ros.core.ekf import ZuptEkf

    return ZuptEkf(n_states=15, arw_rad_per_sqrt_s=1e-3, vrw_m_s_per_sqrt_s=1e-3,
                   zupt_sigma_mps=0.01)


@needs_c
def test_the_touchdown_strapdown_in_the_kernel_equals_python_on_a_simulated_swing():
    """`kernel.strapdown_velocities` against `ZuptEkf.strapdown_velocities` from a navigator's
    state mid-run: the held rows of a clipped running swing through the next stance (rows as
    lists, tuples or numpy rows), every first..last, and neither changes the filter."""
    import copy

    assert kernel.STRAPDOWN_BACKEND == "c", "the fit's strapdown changed: _kernel.c must follow"
    w = simulate_walk(8.0, rate_hz=200.0, gait="run", noise=NOISE, seed=3,
                      gyro_range_rad_s=math.radians(800.0), mounting_rpy_rad=(0.05, -0.1, 0.0))
    nav = Navigator(NavConfig())
    clipped = np.flatnonzero(np.abs(w.gyro_rad_s).max(axis=1) >= math.radians(800.0) - 1e-9)
    k0 = int(clipped[clipped > 1000][0])  # a clipped swing after the alignment
    nav.run(w.t_s[:k0], w.gyro_rad_s[:k0], w.accel_m_s2[:k0])
    ekf = nav.ekf
    before = copy.deepcopy(ekf)
    sl = slice(k0, k0 + 160)
    t, gyros, accels = w.t_s[sl].tolist(), w.gyro_rad_s[sl].tolist(), w.accel_m_s2[sl].tolist()
    t_last, gap = nav._t_last, nav._max_gap_s
    assert nav._aligned and t_last is not None
    for first, last in ((150, 159), (0, 159), (0, 0), (159, 159), (60, 80), (-3, 5), (10, 9)):
        want = _python_strapdown(ekf, t_last, gap, t[:last + 1], gyros[:last + 1],
                                 accels[:last + 1], first, last)
        for rows in (gyros, [tuple(g) for g in gyros], list(w.gyro_rad_s[sl])):
            got = kernel.strapdown_velocities(ekf, t_last, gap, t[:last + 1], rows[:last + 1],
                                              accels[:last + 1], first, last)
            _assert_velocities_equal(got, want)
    assert len(want) == 0  # (10, 9): no rows asked for
    assert np.array_equal(ekf.cov, before.cov) and ekf.vel == before.vel and ekf.q == before.q
    assert ekf._w_prev == before._w_prev and ekf._f_nav_prev == before._f_nav_prev
    full = kernel.strapdown_velocities(ekf, t_last, gap, t, gyros, accels, 0, 159)
    assert max(abs(v) for v in full) > 1.0  # a swing: the foot moved


@needs_c
def test_the_touchdown_strapdown_in_the_kernel_equals_python_on_random_inputs():
    """Random states (attitude, velocity, biases, the last rate and specific force, gravity)
    and rows: rates from 0 (the quaternion's Taylor branch below 1e-6 rad) to 30 rad/s, steps
    from 1e-5 s to the gap limit; and the gap rule: a step beyond the limit, a step back or a
    NaN time gives None on both paths."""
    rng = np.random.default_rng(11)
    for trial in range(200):
        ekf = _filter()
        q = rng.normal(size=4)
        ekf.q = tuple((q / np.linalg.norm(q)).tolist())
        ekf.vel, ekf.bg, ekf.ba, ekf._w_prev, ekf._f_nav_prev = (
            tuple((rng.normal(size=3) * s).tolist()) for s in (3.0, 0.05, 0.3, 10.0, 20.0))
        ekf.gravity_m_s2 = float(rng.uniform(9.7, 9.9))
        n = int(rng.integers(1, 120))
        gap = 0.05
        t_last = float(rng.uniform(-10.0, 10.0))
        t = (t_last + np.cumsum(rng.uniform(1e-5, gap, size=n))).tolist()
        scale = rng.choice([0.0, 1e-7, 1.0, 30.0])
        gyros = (rng.normal(size=(n, 3)) * scale).tolist()
        if scale == 0.0:
            ekf.bg = ekf._w_prev = (0.0, 0.0, 0.0)
        accels = (rng.normal(size=(n, 3)) * 30.0).tolist()
        last = int(rng.integers(0, n))
        first = int(rng.integers(-1, last + 2))
        args = (ekf, t_last, gap, t, gyros, accels, first, last)
        want = _python_strapdown(*args)
        _assert_velocities_equal(kernel.strapdown_velocities(*args), want)
        if trial % 4 == 0:
            bad = list(t)
            bad[int(rng.integers(0, n))] = rng.choice([np.nan, t_last - 1.0, bad[-1] + 1.0])
            args = (ekf, t_last, gap, bad, gyros, accels, first, last)
            assert kernel.strapdown_velocities(*args) is None and _python_strapdown(*args) is None


@needs_c
def test_the_touchdown_strapdown_in_the_kernel_refuses_bad_rows_with_a_clear_error():
    ekf = _filter()
    t, g, a = [0.01, 0.02], [[0.0] * 3] * 2, [[0.0, 0.0, -9.8]] * 2
    with pytest.raises(ValueError, match="a gyro row is not 3 numbers"):
        kernel.strapdown_velocities(ekf, 0.0, 0.1, t, [[0.0, 0.0]] * 2, a, 0, 1)
    with pytest.raises(TypeError):
        kernel.strapdown_velocities(ekf, 0.0, 0.1, t, g, [["x", 0.0, 0.0]] * 2, 0, 1)
    with pytest.raises(IndexError, match="fewer rows"):
        kernel.strapdown_velocities(ekf, 0.0, 0.1, t, g[:1], a, 0, 1)
    assert kernel.strapdown_velocities(ekf, 0.0, 0.1, t, g, a, 0, 1) is not None


@needs_c
def test_the_touchdown_fit_gives_the_same_track_with_the_compiled_strapdown(monkeypatch):
    """A simulated clipped run whose swings are fitted at their touchdown: the same positions,
    velocities and fitted clips with the compiled strapdown as with the Python one; the swings
    released after their fit are navigated by the kernel (`Navigator._step_released`)."""
    w = simulate_walk(20.0, rate_hz=200.0, gait="run", noise=NOISE, seed=2,
                      gyro_range_rad_s=math.radians(700.0), mounting_rpy_rad=(0.05, -0.1, 0.0))
    out = {}
    for backend in ("python", "c"):
        monkeypatch.setattr(kernel, "STRAPDOWN_BACKEND", backend)
        nav = Navigator(NavConfig())
        res = nav.run(w.t_s, w.gyro_rad_s, w.accel_m_s2)
        out[backend] = (res, nav.repair.touchdown_fits, nav.repair.touchdown_unfitted)
        assert nav.kernel_samples > 0.85 * len(w.t_s)  # without the released swings: 54 %
    (py, fits_py, unfit_py), (c, fits_c, unfit_c) = out["python"], out["c"]
    assert fits_c == fits_py > 10 and unfit_c == unfit_py
    for name in ("position", "velocity", "attitude"):
        a, b = getattr(py, name), getattr(c, name)
        assert np.max(np.abs(a - b)) <= 1e-12 * max(np.max(np.abs(a)), 1.0), name


def test_the_fingerprint_ignores_comments_docstrings_and_layout_but_not_code():
    base = 'def f(x):\n    """Doc."""\n    return (x +\n            1)  # one\n'
    same = 'def f(x):\n    """Other doc."""\n    # a comment\n    return (x\n            + 1)\n'
    other = 'def f(x):\n    """Doc."""\n    return x + 2\n'
    toks = list(kernel._tokens(base))
    assert toks == list(kernel._tokens(same))
    assert toks != list(kernel._tokens(other))
    assert "Doc." not in "".join(toks) and "return" in toks


def _detector_state(det):
    ft, d = det.footfall, det.durations
    keep = {k: (list(v) if hasattr(v, "maxlen") else v) for k, v in vars(ft).items()
            if k != "durations"}
    return keep, dict(vars(d)), list(det.buffer)


@needs_c
@pytest.mark.parametrize(("preset", "path"), [
    ("xio", "xio-gait-tracking/short_walk.csv"),
    ("koroglu_running", "koroglu-running/SensorConnectData_51_GDLBIO.mat")])
def test_footfall_decisions_in_the_kernel_equal_the_python_loop(monkeypatch, data_dir, preset,
                                                                path):
    from zupt_ros.io.datasets import load_preset

    assert kernel.FOOTFALL_BACKEND == "c", "the footfall code changed: _kernel.c must follow"
    rec = load_preset(preset, data_dir / path)
    # a stand (3 s still) in the middle: the floors and onsets are forgotten there
    n = len(rec.t_s)
    still = np.tile(rec.gyro_rad_s[:1] * 0.0, (600, 1)), np.tile(rec.accel_m_s2[:1], (600, 1))
    gyro = np.concatenate([rec.gyro_rad_s[: n // 2], still[0], rec.gyro_rad_s[n // 2:]])
    accel = np.concatenate([rec.accel_m_s2[: n // 2], still[1], rec.accel_m_s2[n // 2:]])
    rate = 1.0 / float(np.median(np.diff(rec.t_s)))
    params = NavConfig().detector.to_params(rate, 9.80665)
    out = {}
    for backend in ("python", "c"):
        monkeypatch.setattr(kernel, "FOOTFALL_BACKEND", backend)
        det = StreamingDetector(params)
        cuts = [0, 5, 70, 3000, len(gyro) // 2 + 300, len(gyro)]
        stance = np.concatenate([det.update_batch(gyro[a:b], accel[a:b])[0]
                                 for a, b in zip(cuts[:-1], cuts[1:], strict=True)])
        out[backend] = stance, _detector_state(det)
    assert np.array_equal(out["python"][0], out["c"][0])
    assert out["python"][1] == out["c"][1]
    stance = out["c"][0]
    onsets = np.flatnonzero(stance[1:] & ~stance[:-1])
    assert 0.05 < stance.mean() < 0.95 and len(onsets) >= 5  # a gait, not a trivial one


def _ceiling_state(gate):
    return ([(c.ceiling, c.levels, c.sign, list(c.window), c.before, c.done, c.candidate)
             for c in gate.ceilings], gate._prev_abs_gyro, gate.clipped, gate.saturated,
            gate.gyro_peak_rad_s)


def _clipped_inputs(data_dir):
    """(t, gyro, accel) with flat tops: Koroglu run 53 (pitch near 500 deg/s), simulated
    jog / run clipped at 500 deg/s, and a run whose rate later exceeds its ceiling by 6 %, on
    its axis or on another."""
    from zupt_ros.io.datasets import load_preset

    rec = load_preset("koroglu_running",
                      data_dir / "koroglu-running" / "SensorConnectData_53_GDLBIO.mat")
    out = [(rec.t_s, rec.gyro_rad_s, rec.accel_m_s2)]
    for gait, seed, rate_hz in (("jog", 1, 200.0), ("run", 3, 400.0)):
        w = simulate_walk(30.0, rate_hz=rate_hz, gait=gait, seed=seed,
                          gyro_range_rad_s=math.radians(500.0),
                          mounting_rpy_rad=(0.05, -0.1, 0.0))
        out.append((w.t_s, w.gyro_rad_s, w.accel_m_s2))
    t, gyro, accel = out[-1]
    gyro = gyro.copy()
    late = np.abs(gyro[:, 1]) >= math.radians(499.0)
    late[: len(t) // 2] = False
    gyro[np.flatnonzero(late)[:3], 1] *= 1.06  # refutes the learnt ceiling
    out.append((t, gyro, accel))
    gyro = out[-2][1].copy()  # the same run, its roll rate 6 % beyond y's ceiling once:
    gyro[np.flatnonzero(late)[3], 0] = math.radians(530.0)  # refuted by another axis
    out.append((t, gyro, accel))
    return out


@needs_c
@pytest.mark.parametrize(("band", "clip_band"), [(0.0, None), (0.02, None), (0.0, 0.03)])
def test_gyro_clip_flags_in_the_kernel_equal_the_python_loop(monkeypatch, data_dir, band,
                                                             clip_band):
    import dataclasses

    from zupt_ros.core.input_gate import InputGate

    assert kernel.CEILING_BACKEND == "c", "the ceiling code changed: _kernel.c must follow"
    imu = dataclasses.replace(NavConfig().imu, gyro_clip_shared_band=band)
    if clip_band is not None:  # the band below a learnt ceiling (`imu.gyro_clip_band`)
        imu = dataclasses.replace(imu, gyro_clip_band=clip_band)
    for t, gyro, accel in _clipped_inputs(data_dir):
        n = len(t)
        cuts = [0, 3, 40, 41, 60, n // 3, n // 3 + 7, n // 2, n]
        out = {}
        for backend in ("python", "c"):
            monkeypatch.setattr(kernel, "CEILING_BACKEND", backend)
            gate, flags = InputGate(imu), []
            for a, b in zip(cuts[:-1], cuts[1:], strict=True):
                if b - a == 1:  # one sample through `check`
                    assert gate.check(t[a], gyro[a], accel[a]) is None
                    flags.append(np.array([gate.last_clip_gyro or (False,) * 3]))
                else:
                    flags.append(gate.check_batch(t[a:b], gyro[a:b], accel[a:b])[2])
            out[backend] = np.concatenate(flags), _ceiling_state(gate)
        assert np.array_equal(out["python"][0], out["c"][0])
        assert out["python"][1] == out["c"][1]
        assert out["c"][0].any(axis=1).sum() > 100  # flat tops were learnt and flagged


# -- the per-sample stream of `Navigator.feed` / `push` (`kernel.Stream`) -------------------
STATE_FIELDS = ("position_m", "velocity_mps", "covariance", "attitude_q", "gyro_bias_rad_s",
                "sigma_par_m", "sigma_perp_m", "sigma_par_analytic_m", "sigma_perp_analytic_m",
                "walking_direction_ne")
STATE_EXACT = ("t_s", "accepted", "rejection", "aligned", "stance")


def _bad_stream(t, gyro, accel):
    """The samples of a recording as a stream with bad input: NaN, a duplicate stamp, a stamp
    backwards, a single time outlier, a sample beyond the hard limits, accelerometer samples at
    full scale, a 0.5 s gap, a confirmed backward time jump (the navigation restarts), a
    confirmed forward one, and samples given as tuples, lists and float32 arrays besides
    float64 rows."""
    t, gyro, accel = t.copy(), gyro.copy(), accel.copy()
    n = len(t)
    gyro[2500, 1] = np.nan
    t[2600] = t[2599]
    t[2700] = t[2699] - 0.004
    t[2800] += 50.0
    accel[3500, 2] = 1e4
    accel[3600:3603, 0] = NavConfig().imu.accel_range_m_s2
    t[4400:] -= 100.0  # confirmed after a few samples: a restart at the new time line
    t[5500:] += 30.0  # a forward jump: the samples held until it is confirmed, then a gap
    keep = np.ones(n, dtype=bool)
    keep[3000:3050] = False  # a gap
    out = []
    for k in np.flatnonzero(keep).tolist():
        g, a = gyro[k], accel[k]
        if k % 3 == 0:
            g, a = tuple(g.tolist()), tuple(a.tolist())
        elif k % 5 == 0:
            g, a = g.tolist(), a.tolist()
        elif k % 11 == 0:
            g = g.astype(np.float32)
        out.append((float(t[k]) if k % 2 else t[k], g, a))
    return out


def _stream_run(monkeypatch, cfg, samples, fast, mode):
    """(per sample: rejection reason, the state (push: returned; feed: `state()` of every 4th
    sample), `stance`; the navigator) with the compiled stream on or off."""
    from zupt_ros.core import pipeline

    monkeypatch.setattr(pipeline, "_FAST_BACKEND", fast)
    nav = Navigator(cfg, rate_hz=cfg.input.nominal_rate_hz or 100.0)
    out = []
    for k, (t, g, a) in enumerate(samples):
        if mode == "push":
            st = nav.push(t, g, a)
            out.append((st.rejection, st, nav.stance))
        else:
            reason = nav.feed(t, g, a)
            out.append((reason, nav.state() if k % 4 == 0 else None, nav.stance))
    return out, nav


def _assert_same_states(py, c):
    assert len(py) == len(c)
    for k, ((r0, s0, st0), (r1, s1, st1)) in enumerate(zip(py, c, strict=True)):
        assert r0 == r1 and st0 == st1, k
        assert (s0 is None) == (s1 is None), k
        if s0 is None:
            continue
        for name in STATE_EXACT:
            assert getattr(s0, name) == getattr(s1, name), (k, name)
        for name in STATE_FIELDS:
            a = np.asarray(getattr(s0, name), dtype=float)
            b = np.asarray(getattr(s1, name), dtype=float)
            assert np.array_equal(np.isnan(a), np.isnan(b)), (k, name)
            fin = np.isfinite(a)
            scale = max(float(np.abs(a[fin]).max(initial=0.0)), 1e-300)
            assert float(np.abs(a - b)[fin].max(initial=0.0)) <= 1e-9 * scale, (k, name)


def _counters(nav):
    g = nav.gate
    return (dict(g.rejections), dict(g.clipped), g.accepted, g.saturated, g.time_jumps,
            nav.gaps, nav.realignments, nav.jump_resets, nav.tilt_rejections, nav.gait.samples,
            nav.gait.stance_samples, nav.gait.version, nav.gait.footfalls, nav.repair.rebuilt,
            nav.repair.unresolved, nav.ekf.gated_zupts)


@needs_c
@pytest.mark.parametrize(("states", "mode"), [(15, "push"), (15, "feed"), (9, "push")])
def test_feed_and_push_through_the_stream_equal_the_python_path(monkeypatch, states, mode):
    """A walk with bad input (`_bad_stream`) through `push` / `feed`: the compiled stream gives
    the Python path's states to 1e-9, its stance decisions, rejections and every counter, and
    navigates most samples (counted in `Navigator.kernel_samples`)."""
    assert kernel.STREAM_BACKEND == "c"
    w = _walk(60.0)
    samples = _bad_stream(w.t_s, w.gyro_rad_s, w.accel_m_s2)
    cfg = NavConfig().replace(**{"filter.states": states})
    py, nav_py = _stream_run(monkeypatch, cfg, samples, False, mode)
    c, nav_c = _stream_run(monkeypatch, cfg, samples, True, mode)
    _assert_same_states(py, c)
    assert _counters(nav_py) == _counters(nav_c)
    reasons = {r for r, _, _ in c if r is not None}
    assert {"non_finite", "time_not_increasing", "time_outlier", "beyond_hard_limit"} <= reasons
    assert nav_c.gaps == 2 and nav_c.jump_resets == 1 and nav_c.time_jumps == 2
    assert nav_c.clipped["clipped_accel_x"] == 3
    assert nav_py.kernel_samples == 0
    # (the counter restarts with the navigation, at the backward jump)
    jump = next(k for k in range(1, len(samples)) if samples[k][0] < samples[k - 1][0] - 50.0)
    assert nav_c.kernel_samples > 0.8 * (len(samples) - jump)


@needs_c
def test_push_through_the_stream_equals_the_python_path_on_a_clipped_run(monkeypatch):
    """A run whose gyro clips (`PeakRepair` rebuilds the peaks in Python; the gate's learnt
    ceilings see every sample above their search level), whose accelerometer saturates at 4 g
    at impact and whose ZUPTs exceed the innovation gate (the stream hands those samples to
    Python after its detector decided them)."""
    w = simulate_walk(30.0, rate_hz=200.0, gait="run", noise=NOISE, seed=1,
                      gyro_range_rad_s=math.radians(1000.0), accel_range_m_s2=4.0 * 9.80665,
                      mounting_rpy_rad=(0.05, -0.1, 0.0))
    samples = list(zip(w.t_s.tolist(), w.gyro_rad_s, w.accel_m_s2, strict=True))
    cfg = NavConfig().replace(**{"input.nominal_rate_hz": 200.0,
                                 "imu.accel_range_m_s2": 4.0 * 9.80665})
    py, nav_py = _stream_run(monkeypatch, cfg, samples, False, "push")
    c, nav_c = _stream_run(monkeypatch, cfg, samples, True, "push")
    _assert_same_states(py, c)
    assert _counters(nav_py) == _counters(nav_c)
    assert nav_c.repair.rebuilt > 10 and nav_c.ekf.gated_zupts > 0
    assert sum(nav_c.clipped[f"clipped_accel_{a}"] for a in "xyz") > 10  # counted in C
    assert nav_c.kernel_samples > 0.5 * len(samples)


def test_the_stream_mirrors_the_current_python_code():
    """A change to the code the per-sample stream mirrors (`kernel.MIRRORED_STREAM`) turns it
    off until _kernel.c follows: this fails then."""
    assert (kernel.reference_fingerprint(kernel.MIRRORED_STREAM)
            == kernel.STREAM_FINGERPRINT), "the per-sample path changed: _kernel.c must follow"


def _ceilings(gate):
    return [(list(c.ceiling), [list(v) for v in c.levels], c.sign, list(c.window), c.before,
             c.done, c.candidate) for c in gate.ceilings]


@needs_c
@pytest.mark.parametrize("touchdown_ms", sorted(KERNEL_SHARE))
def test_the_stream_hands_the_gate_back_to_queue_run_and_a_new_navigator(monkeypatch,
                                                                         touchdown_ms):
    """A clipped run fed in turns to `feed`, to `queue` + `navigate_queued` and to `run`, then
    to a new navigator built on the same gate (as the ROS node's reset does): the learnt gyro
    ceilings, which the stream holds while it navigates, reach each of them, so the states,
    the gate's ceilings and counters equal the Python path's."""
    from zupt_ros.core import pipeline
    from zupt_ros.core.input_gate import InputGate

    w = simulate_walk(40.0, rate_hz=200.0, gait="run", noise=NOISE, seed=3,
                      gyro_range_rad_s=math.radians(1000.0), mounting_rpy_rad=(0.05, -0.1, 0.0))
    t, gyro, accel = w.t_s, w.gyro_rad_s, w.accel_m_s2
    cfg = NavConfig().replace(**{"filter.clip_touchdown_max_ms": touchdown_ms})
    out = {}
    for fast in (False, True):
        monkeypatch.setattr(pipeline, "_FAST_BACKEND", fast)
        gate = InputGate(cfg.imu)
        nav = Navigator(cfg, rate_hz=200.0, gate=gate)
        rows, ceil = [], []
        for k in range(0, 3000):
            nav.feed(t[k], gyro[k], accel[k])
        rows.append(nav.state().position_m)
        for k in range(3000, 3400):
            nav.queue(t[k], gyro[k], accel[k])
        rows.append(nav.navigate_queued().position[-1])
        ceil.append(_ceilings(gate))
        for k in range(3400, 5000):
            nav.feed(t[k], gyro[k], accel[k])
        rows.append(nav.run(t[5000:5400], gyro[5000:5400], accel[5000:5400]).position[-1])
        for k in range(5400, 6000):
            nav.feed(t[k], gyro[k], accel[k])
        # (the stream holds the gate's ceilings while it navigates: a navigator built on the
        # gate takes them back)
        nav = Navigator(cfg, rate_hz=200.0, gate=gate)
        ceil.append(_ceilings(gate))
        for k in range(6000, len(t) - 1):
            nav.feed(t[k], gyro[k], accel[k])
        stream_samples = nav.kernel_samples
        nav.feed(t[-1], gyro[-1], accel[-1])
        rows.append(nav.state().position_m)
        nav.sync()
        ceil.append(_ceilings(gate))
        out[fast] = (rows, ceil, dict(gate.clipped), gate.accepted, stream_samples)
    (rows_py, ceil_py, clip_py, acc_py, _), (rows_c, ceil_c, clip_c, acc_c, ks) = out.values()
    for a, b in zip(rows_py, rows_c, strict=True):
        assert np.allclose(a, b, rtol=0.0, atol=1e-9)
    assert ceil_py == ceil_c and clip_py == clip_c and acc_py == acc_c
    assert any(c[0] != [None, None] for c in ceil_c[-1]), "no ceiling learnt: a weak test"
    assert ks > KERNEL_SHARE[touchdown_ms] * (len(t) - 6000)


@needs_c
def test_two_navigators_fed_in_turn_on_one_gate_equal_the_python_path(monkeypatch):
    """Two navigators built on one gate, fed in turns (a few hundred samples each) of a clipped
    run: the one that checks a sample with the gate's rules first takes the learnt ceilings and
    last |gyro| back from the other's stream, so both navigators' states and the gate's
    ceilings and clip counts equal the Python path's."""
    from zupt_ros.core import pipeline
    from zupt_ros.core.input_gate import InputGate

    w = simulate_walk(30.0, rate_hz=200.0, gait="jog", noise=NOISE, seed=4,
                      gyro_range_rad_s=math.radians(800.0), mounting_rpy_rad=(0.05, -0.1, 0.0))
    t, gyro, accel = w.t_s, w.gyro_rad_s, w.accel_m_s2
    cfg = NavConfig()
    bounds = [*range(0, len(t), 300), len(t)]
    out = {}
    for fast in (False, True):
        monkeypatch.setattr(pipeline, "_FAST_BACKEND", fast)
        gate = InputGate(cfg.imu)
        navs = (Navigator(cfg, rate_hz=200.0, gate=gate), Navigator(cfg, rate_hz=200.0, gate=gate))
        for j in range(len(bounds) - 1):
            for k in range(bounds[j], bounds[j + 1]):
                navs[j % 2].feed(t[k], gyro[k], accel[k])
        rows = [nav.state().position_m for nav in navs]
        for nav in navs:
            nav.sync()
        out[fast] = (rows, _ceilings(gate), dict(gate.clipped), gate.saturated, gate.accepted,
                     [nav.repair.rebuilt for nav in navs], sum(n.kernel_samples for n in navs))
    (rows_py, *rest_py, _), (rows_c, *rest_c, ks) = out.values()
    for a, b in zip(rows_py, rows_c, strict=True):
        assert np.allclose(a, b, rtol=0.0, atol=1e-9)
    assert rest_py == rest_c
    assert rest_c[1]["clipped_gyro_y"] > 100, "no clipped sample: a weak test"
    assert ks > 0.2 * len(t)


@needs_c
@pytest.mark.parametrize("fast", [False, True])
def test_a_navigator_pickles_and_copies_mid_walk(monkeypatch, fast):
    """`pickle`, `copy.deepcopy` and `copy.copy` of a navigator in the middle of a walk (on the
    compiled stream, not picklable, which hands its state back first): the original goes on with
    the states of a navigator never copied; a pickled or deep copy, fed the rest of the walk,
    gives the original's states exactly (the EKF's scratch views made again), on a stream of its
    own; a shallow copy does not share the stream."""
    import copy
    import pickle

    from zupt_ros.core import pipeline

    monkeypatch.setattr(pipeline, "_FAST_BACKEND", fast)
    w = _walk(30.0)
    t, gyro, accel = w.t_s, w.gyro_rad_s, w.accel_m_s2
    ref = Navigator(NavConfig(), rate_hz=100.0)
    for k in range(len(t)):
        ref.feed(t[k], gyro[k], accel[k])
    nav = Navigator(NavConfig(), rate_hz=100.0)
    for k in range(2000):
        nav.feed(t[k], gyro[k], accel[k])
    assert (nav._fast_c is not None) == fast, "not streaming: a weak test"
    copies = [pickle.loads(pickle.dumps(nav)), copy.deepcopy(nav)]
    assert copy.copy(nav).__dict__.get("_fast_c") is None
    for k in range(2000, len(t)):
        for n in (nav, *copies):
            n.feed(t[k], gyro[k], accel[k])
    final = nav.state().position_m
    assert np.allclose(final, ref.state().position_m, rtol=0.0, atol=1e-12)
    for c in copies:
        assert np.array_equal(c.state().position_m, final)
        assert (c._fast_c is not None) == fast
        assert not fast or c._fast_c is not nav._fast_c
    if fast:
        assert nav.kernel_samples > 0.5 * len(t)


def _rolling_walk(seconds):
    """A straight walk north whose foot rolls toe down at 5 deg/s through every stance (the
    simulator's walking preset): the rolling foot's consider term (`zupt.roll_lever_sigma_m`,
    `ZuptEkf.zero_velocity_update`) is not zero, unlike on `_walk`'s still foot."""
    cfg = NavConfig()
    return simulate_walk(seconds, rate_hz=100.0, gait="walk", path="straight", seed=5,
                         noise=ImuNoise(cfg.imu.arw_rad_per_sqrt_s, cfg.imu.vrw_m_s_per_sqrt_s))


def _rolling_share(ekf, covariance) -> float:
    """The rolling foot's term h^2 u_n^2 as a share of the north position variance."""
    return ekf.roll_lever_var * ekf._roll_u[0] ** 2 / float(covariance[6, 6])


@needs_c
@pytest.mark.parametrize("formulation", ["invariant", "standard"])
def test_both_backends_agree_on_a_rolling_foot_in_chunks(monkeypatch, formulation):
    """A walk whose foot rolls in stance, with a rejected row, run in chunks: the rolling
    foot's term is most of the along-track position variance, and the kernel gives the Python
    path's numbers with it (its stride sums u too)."""
    w = _rolling_walk(40.0)
    gyro = w.gyro_rad_s.copy()
    gyro[1500] = np.nan
    cfg = NavConfig().replace(**{"filter.formulation": formulation})
    us = {}
    for backend in ("python", "c"):
        monkeypatch.setattr(kernel, "BACKEND", backend)
        nav = Navigator(cfg)
        nav.run(w.t_s, gyro, w.accel_m_s2)
        us[backend] = (nav.ekf._roll_u, nav.kernel_samples)
    np.testing.assert_allclose(us["c"][0], us["python"][0], rtol=1e-9, atol=1e-12)
    assert us["python"][1] == 0 and us["c"][1] > 0.9 * len(w.t_s)
    py, c, nav = _both(monkeypatch, cfg, w.t_s, gyro, w.accel_m_s2, chunks=3,
                       keep_full_covariance=True)
    _assert_same(py, c, full=True)
    assert _rolling_share(nav.ekf, c[-1].covariance[-1]) > 0.5


@needs_c
@pytest.mark.parametrize("mode", ["push", "feed"])
def test_the_stream_equals_the_python_path_on_a_rolling_foot(monkeypatch, mode):
    """`push` / `feed` on a walk whose foot rolls in stance, with bad input (`_bad_stream`: a
    gap, a backward time jump that restarts the navigation, a forward one): the stream's
    states equal the Python path's with the rolling foot's term in them, which each
    re-initialisation starts again."""
    w = _rolling_walk(60.0)
    samples = _bad_stream(w.t_s, w.gyro_rad_s, w.accel_m_s2)
    py, nav_py = _stream_run(monkeypatch, NavConfig(), samples, False, mode)
    c, nav_c = _stream_run(monkeypatch, NavConfig(), samples, True, mode)
    _assert_same_states(py, c)
    assert _counters(nav_py) == _counters(nav_c)
    np.testing.assert_allclose(nav_c.ekf._roll_u, nav_py.ekf._roll_u, rtol=1e-9, atol=1e-12)
    assert nav_c.gaps == 2 and nav_c.jump_resets == 1
    # (the counter restarts with the navigation, at the backward jump)
    jump = next(k for k in range(1, len(samples)) if samples[k][0] < samples[k - 1][0] - 50.0)
    assert nav_c.kernel_samples > 0.8 * (len(samples) - jump)
    # before the gap the term is a large part of the along-track variance
    gap = next(k for k in range(1, len(samples)) if 0.3 < samples[k][0] - samples[k - 1][0] < 1)
    off, _ = _stream_run(monkeypatch, NavConfig().replace(**{"zupt.roll_lever_sigma_m": 0.0}),
                         samples[:gap], True, mode)
    last = max(k for k in range(gap) if c[k][1] is not None)
    assert c[last][1].covariance[6, 6] > 1.5 * off[last][1].covariance[6, 6]


@needs_c
@pytest.mark.parametrize("fast", [False, True])
def test_a_copy_mid_walk_carries_the_rolling_foots_term_on(monkeypatch, fast):
    """`pickle` / `copy.deepcopy` of a navigator on a rolling foot (on the compiled stream or
    not): the copy, fed the rest of the walk, gives the original's covariance exactly."""
    import copy
    import pickle

    from zupt_ros.core import pipeline

    monkeypatch.setattr(pipeline, "_FAST_BACKEND", fast)
    w = _rolling_walk(30.0)
    nav = Navigator(NavConfig(), rate_hz=100.0)
    for k in range(1500):
        nav.feed(w.t_s[k], w.gyro_rad_s[k], w.accel_m_s2[k])
    assert (nav._fast_c is not None) == fast, "not streaming: a weak test"
    copies = [pickle.loads(pickle.dumps(nav)), copy.deepcopy(nav)]
    for k in range(1500, len(w.t_s)):
        for n in (nav, *copies):
            n.feed(w.t_s[k], w.gyro_rad_s[k], w.accel_m_s2[k])
    final = nav.state().covariance
    for c in copies:
        assert np.array_equal(c.state().covariance, final)
    assert _rolling_share(nav.ekf, final) > 0.3


@needs_c
def _fed_navigator(monkeypatch, fast: bool, walk, n: int) -> Navigator:
    """A default navigator at 100 Hz on the compiled stream (``fast``) or the Python path, fed
    the first ``n`` samples of ``walk``; asserts which path it took."""
    from zupt_ros.core import pipeline

    monkeypatch.setattr(pipeline, "_FAST_BACKEND", fast)
    nav = Navigator(NavConfig(), rate_hz=100.0)
    for k in range(n):
        nav.feed(walk.t_s[k], walk.gyro_rad_s[k], walk.accel_m_s2[k])
    assert (nav._fast_c is not None) == fast, "not streaming: a weak test"
    return nav


def test_a_gate_restarted_under_the_stream_accepts_as_on_the_python_path(monkeypatch):
    """`InputGate.restart` while a navigator streams on the gate (the stream's copy of the clock
    is stale then): the next sample, 3 ms before the last one, is accepted as the Python gate
    accepts the first sample after a restart (not counted ``time_not_increasing``), and the
    walk goes on with the Python path's states."""

    w = _walk(30.0)
    t, gyro, accel = w.t_s, w.gyro_rad_s, w.accel_m_s2
    out = {}
    for fast in (False, True):
        nav = _fed_navigator(monkeypatch, fast, w, 2000)
        nav.gate.restart()
        reasons = [nav.feed(t[1999] - 0.003, gyro[2000], accel[2000])]
        reasons += [nav.feed(t[k], gyro[k], accel[k]) for k in range(2000, 2500)]
        out[fast] = (reasons, dict(nav.gate.rejections), nav.gate.accepted,
                     nav.state().position_m)
    (r_py, rej_py, acc_py, p_py), (r_c, rej_c, acc_c, p_c) = out.values()
    assert r_py == r_c and rej_py == rej_c and acc_py == acc_c
    assert r_c[0] is None
    assert np.allclose(p_py, p_c, rtol=0.0, atol=1e-9)


@needs_c
def test_the_compiled_stream_refuses_bad_construction_arguments_with_a_clear_error():
    """`_kernel.Stream` given None or wrong-sized arrays raises TypeError / ValueError naming
    the argument (never a SystemError of an error return without an exception)."""
    from zupt_ros.core import _kernel

    with pytest.raises(TypeError, match="params must not be None"):
        _kernel.Stream(*([None] * 19))
    with pytest.raises(ValueError, match="params must hold"):
        _kernel.Stream(np.zeros(3), *([None] * 18))
    with pytest.raises(TypeError):
        _kernel.Stream(np.zeros(3))


@needs_c
def test_a_navigator_dropped_while_streaming_is_freed(monkeypatch):
    """A navigator dropped in the middle of the compiled stream is freed by the cycle collector
    with its gate (the stream refers to the gate, the gate to the navigator holding the
    stream): no navigator leaked per navigation in a long process."""
    import gc
    import weakref

    w = _walk(25.0)
    refs = []
    for _ in range(3):
        nav = Navigator(NavConfig(), rate_hz=100.0)
        for k in range(2000):
            nav.feed(w.t_s[k], w.gyro_rad_s[k], w.accel_m_s2[k])
        assert nav._fast_c is not None, "not streaming: a weak test"
        refs += [weakref.ref(nav), weakref.ref(nav.gate), weakref.ref(nav._fast)]
        del nav
    gc.collect()
    assert [r() for r in refs] == [None] * len(refs)


def _bad_arguments(t, g, a, t_before):
    """(name, (t_s, gyro, accel)) of odd or bad `feed` / `push` arguments at a sample."""
    gl, al = g.tolist(), a.tolist()
    return [
        ("numpy int stamp", (np.int64(int(t * 1000)) / 1000, gl, al)),
        ("float32 vectors", (t, g.astype(np.float32), a.astype(np.float32))),
        ("int array", (t, np.array([0, 0, 0]), al)), ("list of ints", (t, [0, 0, 1], al)),
        ("numpy scalars", (t, [np.float64(v) for v in gl], al)),
        ("bool", (t, [True, 0.0, 0.0], al)),
        ("two values", (t, gl[:2], al)), ("four values", (t, [*gl, 0.0], al)),
        ("None gyro", (t, None, al)), ("None stamp", (None, gl, al)),
        ("str stamp", ("abc", gl, al)), ("numeric str stamp", (str(t), gl, al)),
        ("str item", (t, ["a", 0.0, 0.0], al)), ("str vector", (t, "abc", al)),
        ("(1, 3)", (t, g.reshape(1, 3), al)), ("(3, 1)", (t, g.reshape(3, 1), al)),
        ("strided", (t, np.repeat(g, 2)[::2], al)), ("big-endian", (t, g.astype(">f8"), al)),
        ("complex", (t, [1j, 0.0, 0.0], al)), ("huge int", (t, [10**400, 0.0, 0.0], al)),
        ("huge int stamp", (10**400, gl, al)), ("NaN", (t, [math.nan, 0.0, 0.0], al)),
        ("inf stamp", (math.inf, gl, al)), ("-inf", (t, gl, [-math.inf, 0.0, 0.0])),
        ("1e300", (t, [1e300, 0.0, 0.0], al)), ("same stamp", (t_before, gl, al)),
        ("backward", (t_before - 0.005, gl, al)), ("memoryview", (t, memoryview(g.copy()), al)),
        ("dict", (t, {0: 1, 1: 2, 2: 3}, al)), ("generator", (t, (v for v in gl), al)),
    ]


@needs_c
def test_odd_and_bad_arguments_give_the_python_paths_result_on_the_stream(monkeypatch):
    """`push` of odd argument types (numpy scalars, float32, ints, lists, memoryviews) and bad
    ones (None, strings, wrong lengths or shapes, complex, huge ints, NaN, inf, stamps not
    increasing) on the compiled stream: the same exception type and message, or the same state
    and rejection, as the Python path, and the walk after them gives the same state."""

    w = _walk(30.0)
    t, gyro, accel = w.t_s, w.gyro_rad_s, w.accel_m_s2
    out = {}
    for fast in (False, True):
        nav = _fed_navigator(monkeypatch, fast, w, 1500)
        log = []
        for name, args in _bad_arguments(float(t[1500]), gyro[1500], accel[1500], float(t[1499])):
            try:
                s = nav.push(*args)
                log.append((name, s.accepted, s.rejection, s.t_s, s.position_m.tolist()))
            except Exception as e:  # noqa: BLE001 - the exception itself is compared
                log.append((name, type(e).__name__, str(e)))
        for k in range(1501, 2500):
            nav.feed(t[k], gyro[k], accel[k])
        out[fast] = (log, nav.state().position_m, dict(nav.gate.rejections), nav.gate.accepted)
    (log_py, p_py, *rest_py), (log_c, p_c, *rest_c) = out.values()
    for a, b in zip(log_py, log_c, strict=True):
        if len(a) == 5 and len(b) == 5:
            assert a[:4] == b[:4] and np.allclose(a[4], b[4], rtol=0.0, atol=1e-9), a[0]
        else:
            assert a == b
    assert rest_py == rest_c and np.allclose(p_py, p_c, rtol=0.0, atol=1e-9)
    assert sum(len(e) == 3 for e in log_c) >= 10  # errors raised, not a weak test
