"""Which per-sample filter loop `Navigator.run` uses, and the bridge to the compiled one.

``BACKEND`` is ``"c"`` when the C99 extension `zupt_ros.core._kernel` (built by setup.py,
optional) is importable, else ``"python"``; the environment variable ``ZUPT_ROS_KERNEL=python``
forces the Python loop (read at import). ``REASON`` says why the Python loop is in use.

The kernel navigates runs of accepted, aligned rows that need nothing Python-only: strapdown
step, P <- Phi P Phi^T + Q with the sparse Phi, the ZUPT (and ZARU) in the Joseph form of
`ekf.ZuptEkf` for either formulation and 9 or 15 states, with the exact left Jacobian in the
invariant correction and the heading kicks' consider term (`ZuptEkf._grow_kick_cov`). It stops
at the first accepted row that is gyro-clipped (`clip_repair` holds it), follows a gap
(> ``input.max_gap_s``) or has a ZUPT whose NIS exceeds ``zupt.innovation_gate`` (state and
covariance restored to before that row: the booking, `ZuptEkf._book_unexplained`, is Python's);
the caller does that row in Python. A `run` given ``stance_velocity_mps`` (a non-zero ZUPT
measurement z) has it in the kernel for the standard formulation; the invariant one's
(H = [-[z x] I 0]) stops the kernel, as above. The Python step (`Navigator._step` with
`ekf.ZuptEkf`) is the reference: both give the same numbers to rounding
(test/test_kernel.py). ``FOOTFALL_BACKEND``: the same for the footfall detector's batch
decisions (`footfall_decide`, bit-identical); ``CEILING_BACKEND``: the same for the gyro clip
flags of the input gate's learnt ceilings (`ceiling_flags`, identical flags and state);
``SIGMAS_BACKEND``: the same for the per-row sigmas of a `run` (`row_sigmas`, bit-identical to
`pipeline.Navigator._sigmas_rows`). ``STRAPDOWN_BACKEND``: the same for the touchdown fit's
strapdown (`strapdown_velocities`, `Navigator._strapdown_velocities`: the velocities over a
held swing, ~12 calls per fitted swing; bit-identical). ``STREAM_BACKEND``: the same for
`Navigator.feed` / `push` one sample at a time (`Stream`): an ordinary sample (finite, in order,
within the hard limits, accelerometer below full scale, gyro unclipped, not at an interleave-block
end; aligned, not degraded, nothing held, the footfall detector) passes the gate, the detector,
the filter step and the gait's counting in one C call on state kept in arrays between calls;
anything else is handed to the Python code, before any state changed or from the detector's
decision on (`STREAM_*`). While it runs, the stream holds the filter, detector, gait counts and
the gate's learnt gyro ceilings (`Navigator.sync` hands them back; the navigator does so
whenever another call needs them).

Each compiled part checks at import that the Python code it mirrors (`MIRRORED`,
`MIRRORED_FOOTFALL`, `MIRRORED_CEILING`, `MIRRORED_SIGMAS`, `MIRRORED_STRAPDOWN`,
`MIRRORED_STREAM`) is the code it was written
against (a hash of its tokens, comments and docstrings aside); after a change there the
Python loop runs until _kernel.c follows and the stored fingerprint is updated
(``kernel.reference_fingerprint()``).
"""

from __future__ import annotations

import hashlib
import io
import os
import textwrap
import tokenize
from pathlib import Path

import numpy as np

try:
    from zupt_ros.core import _kernel
except ImportError as exc:  # not built (no compiler at install): the Python loop
    _kernel, _IMPORT_ERROR = None, f"extension not built ({exc})"
else:
    _IMPORT_ERROR = None

__all__ = ["BACKEND", "CEILING_BACKEND", "FOOTFALL_BACKEND", "REASON", "SIGMAS_BACKEND",
           "STRAPDOWN_BACKEND", "STREAM_BACKEND", "Stream", "available", "ceiling_flags",
           "footfall_decide", "row_sigmas", "run_rows", "strapdown_velocities"]

# State vector layout, as in _kernel.c (S_*).
_Q, _V, _P, _BG, _BA, _WPREV, _FBPREV, _FNPREV = 0, 4, 7, 10, 13, 16, 19, 22
_ZUPTS, _ZUPTED, _STRIDE, _STRIDE_OK, _LASTDT, _QTURN, _QTURN_OK = 25, 26, 27, 28, 29, 30, 34
_TLAST, _STEPS, _STANCE, _LASTSF, _GRAVITY = 35, 36, 37, 38, 41
_SINCEZ, _KICKS, _KICKCOV, _TILT, _TREJ, _TURNS, _HEADM = 42, 43, 49, 52, 59, 60, 63
_CLIPH, _ROLL, _ROLLU, _HBDROP = 66, 67, 70, 72
_STATE_LEN = 73
_PARAMS_LEN, _P_GATE, _P_TILT_COS, _P_TILT_MAX_S, _P_ROLL_VAR = 28, 24, 25, 26, 27
# Gyro ceiling state layout, as in _kernel.c (CI_*, CF_*, CL_MAX).
_CI_LEN, _CF_LEN, _CG_LEN, _CL_MAX = 9, 7, 6, 8
_FLAT_MIN_SAMPLES = 4  # input_gate.FLAT_MIN_SAMPLES (the fewest samples of a flat top)
_CEILING_TOPS = 1  # input_gate.CEILING_TOPS (flat tops at one level that make the ceiling)
# Row sigmas constants, as in _kernel.c (SG_*).
_SG_LEN = 8
_X_LEN = 43  # the per-sample stream's misc state (X_LEN; `Stream`)
_SD_LEN = 20  # the touchdown strapdown's filter state (SD_*; `strapdown_velocities`)

#: The Python code the kernel mirrors, (file, qualified name): the per-sample step of
#: `Navigator`, the filter and its building blocks.
MIRRORED = (
    ("pipeline.py", "Navigator._step"),
    *(("ekf.py", name) for name in (
        "_rotated_quaternion", "_qnormalize", "_rotate", "_small_rotation",
        "_left_jacobian_apply", "_dcm_entries", "ZuptEkf.__init__", "ZuptEkf.propagate",
        "ZuptEkf.add_rotation_noise", "ZuptEkf.add_position_noise", "ZuptEkf.add_heading_noise",
        "ZuptEkf.zero_velocity_update", "_turn_about_vertical", "ZuptEkf._grow_kick_cov",
        "heading_position_moment", "_psd_part", "ZuptEkf._grow_heading_moment",
        "ZuptEkf.zero_angular_rate_update", "ZuptEkf._to_invariant", "ZuptEkf._to_ned",
        "ZuptEkf._apply")),
    *(("kalman.py", name) for name in (
        "transition_matrix", "write_transition_15", "process_noise_diagonal_rate",
        "joseph_update", "velocity_update", "_velocity_update_general")))
#: The Python code the footfall stance decisions of the kernel mirror (`footfall_decide`).
MIRRORED_FOOTFALL = tuple(("detectors.py", name) for name in (
    "FootfallThreshold.__init__", "FootfallThreshold._onset", "FootfallThreshold.decide",
    "DurationFilter.__init__"))
#: The Python code the gyro clip flags of `ceiling_flags` mirror: `InputGate._ceiling_flags`'s
#: loop with the learnt ceilings (`input_gate.GyroCeiling`) and the shared full scale.
MIRRORED_CEILING = tuple(("input_gate.py", name) for name in (
    "GyroCeiling.__init__", "GyroCeiling.update", "GyroCeiling._end_excursion",
    "InputGate._gyro_clip", "InputGate._refute_ceilings",
    "InputGate.shared_clip_level_rad_s",
    "InputGate._ceiling_flags_python"))
#: The Python code the row sigmas of `row_sigmas` mirror: `Navigator._sigmas_rows` and what it
#: calls (the filter's sigmas along the walking direction, the path-aware analytic bound).
MIRRORED_SIGMAS = (
    ("pipeline.py", "Navigator._sigmas_rows"), ("pipeline.py", "Navigator._path_sigmas"),
    ("analytic_bridge.py", "directional_sigmas"), ("path_bound.py", "heading_moment_m2_s"),
    ("path_bound.py", "path_sigmas_m"), ("path_bound.py", "PathBound._relative"),
    ("path_bound.py", "PathBound.moment_batch"))
#: `reference_fingerprint()` of the code the kernel was written against. A change to that code
#: (not to its comments, docstrings or layout) turns the kernel off until _kernel.c follows it.
REFERENCE_FINGERPRINT = "c732e07cabb7913b"
FOOTFALL_FINGERPRINT = "09ccc302742cad93"  # the same for `MIRRORED_FOOTFALL`
CEILING_FINGERPRINT = "36e59c769c491824"  # the same for `MIRRORED_CEILING`
SIGMAS_FINGERPRINT = "21f47cf0e3582731"  # the same for `MIRRORED_SIGMAS`


def reference_fingerprint(mirrored=MIRRORED) -> str:
    """A hash of the tokens of the ``mirrored`` functions (`MIRRORED`, `MIRRORED_FOOTFALL`;
    comments, docstrings and line breaks inside brackets left out), read from the source files
    without importing them."""
    here = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    lines = {}
    for file, qualname in mirrored:
        if file not in lines:
            try:
                text = (here / file).read_text(encoding="utf-8")
            except OSError:  # no readable source (a zipped install): cannot check, so no match
                return "source not readable"
            lines[file] = text.splitlines(keepends=True)
        digest.update(qualname.encode() + b"\0")
        for tok in _tokens(_definition(lines[file], qualname.split("."))):
            digest.update(tok.encode() + b"\0")
    return digest.hexdigest()[:16]


def _definition(lines, path) -> str:
    """The source of the (nested) def or class ``path`` (names) in ``lines``; '' if absent."""
    start, end, indent = 0, len(lines), -1
    for name in path:
        for k in range(start, end):
            text = lines[k]
            depth = len(text) - len(text.lstrip())
            if depth > indent and text.lstrip().startswith((f"def {name}(", f"class {name}(",
                                                            f"class {name}:")):
                indent, start = depth, k
                end = next((j for j in range(k + 1, end) if lines[j].strip()
                            and len(lines[j]) - len(lines[j].lstrip()) <= depth
                            and not lines[j].lstrip().startswith(")")), end)
                break
        else:
            return ""
    return textwrap.dedent("".join(lines[start:end]))


def _tokens(source: str):
    """The significant tokens of ``source``: no comments, blank lines or docstrings."""
    if not source:
        return
    header, depth, expect_doc = False, 0, False
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        kind, text = tok.type, tok.string
        if kind in (tokenize.COMMENT, tokenize.NL):
            continue
        if kind in (tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT):
            yield {tokenize.NEWLINE: ";", tokenize.INDENT: ">", tokenize.DEDENT: "<"}[kind]
            continue
        if expect_doc:
            expect_doc = False
            if kind == tokenize.STRING:
                continue  # the docstring
        if kind == tokenize.NAME and text in ("def", "class"):
            header = True
        elif kind == tokenize.OP:
            depth += text in "([{" and 1 or (-1 if text in ")]}" else 0)
            if header and depth == 0 and text == ":":
                header, expect_doc = False, True
        yield text


if os.environ.get("ZUPT_ROS_KERNEL", "").strip().lower() == "python":
    BACKEND, REASON = "python", "ZUPT_ROS_KERNEL=python"
elif _kernel is None:
    BACKEND, REASON = "python", _IMPORT_ERROR
elif ((_kernel.STATE_LEN, _kernel.PARAMS_LEN) != (_STATE_LEN, _PARAMS_LEN)
      or not hasattr(_kernel, "footfall")):
    BACKEND, REASON = "python", ("extension out of date (rebuild: python setup.py build_ext "
                                 "--inplace)")
elif reference_fingerprint() != REFERENCE_FINGERPRINT:
    BACKEND, REASON = "python", (
        "the Python filter changed since the kernel was written (kernel.MIRRORED): "
        "_kernel.c must follow it, then kernel.REFERENCE_FINGERPRINT")
else:
    BACKEND, REASON = "c", ""


def _part_backend(entry: str, mirrored, fingerprint: str, lengths) -> str:
    """"c" where the extension has the function ``entry``, the code it mirrors (``mirrored``)
    still has ``fingerprint`` and its state lengths (``lengths``: pairs (the extension's
    constant's name, the length here)) agree; else "python"."""
    if (_kernel is None or REASON.startswith(("ZUPT_ROS_KERNEL", "extension"))
            or not hasattr(_kernel, entry)
            or reference_fingerprint(mirrored) != fingerprint
            or any(getattr(_kernel, name, None) != size for name, size in lengths)):
        return "python"
    return "c"


#: The footfall detector's batch decisions (`footfall_decide`): "c" or "python", with its own
#: check of the code it mirrors (`MIRRORED_FOOTFALL`).
FOOTFALL_BACKEND = _part_backend("footfall", MIRRORED_FOOTFALL, FOOTFALL_FINGERPRINT,
                                 (("FOOTFALL_INT_LEN", 25), ("FOOTFALL_FLOAT_LEN", 7)))
#: The gyro clip flags of the input gate's learnt ceilings (`ceiling_flags`): "c" or "python",
#: with its own check of the code it mirrors (`MIRRORED_CEILING`).
CEILING_BACKEND = _part_backend("ceilings", MIRRORED_CEILING, CEILING_FINGERPRINT,
                                (("CEILING_INT_LEN", _CI_LEN), ("CEILING_FLOAT_LEN", _CF_LEN),
                                 ("CEILING_GLOBAL_LEN", _CG_LEN),
                                 ("CEILING_FLAT_MIN_SAMPLES", _FLAT_MIN_SAMPLES),
                                 ("CEILING_TOPS", _CEILING_TOPS)))
#: The per-row sigmas of a `run` (`row_sigmas`): "c" or "python", with its own check of the
#: code it mirrors (`MIRRORED_SIGMAS`).
SIGMAS_BACKEND = _part_backend("sigmas", MIRRORED_SIGMAS, SIGMAS_FINGERPRINT,
                               (("SIGMAS_LEN", _SG_LEN),))

#: The Python code the touchdown fit's strapdown (`strapdown_velocities`) mirrors: the step
#: lengths and gap rule of `Navigator._strapdown_velocities` and the nominal strapdown of
#: `ekf.ZuptEkf.strapdown_velocities`.
MIRRORED_STRAPDOWN = (
    ("pipeline.py", "Navigator._strapdown_velocities"),
    *(("ekf.py", name) for name in (
        "_rotated_quaternion", "_rotate", "ZuptEkf.strapdown_velocities",
        "ZuptEkf.strapdown_start", "ZuptEkf.strapdown_step")))
STRAPDOWN_FINGERPRINT = "3a9bfd742f8abeb5"  # the same for `MIRRORED_STRAPDOWN`
#: The touchdown fit's strapdown (`strapdown_velocities`): "c" or "python", with its own check
#: of the code it mirrors (`MIRRORED_STRAPDOWN`).
STRAPDOWN_BACKEND = _part_backend("strapdown", MIRRORED_STRAPDOWN, STRAPDOWN_FINGERPRINT,
                                  (("STRAPDOWN_STATE_LEN", _SD_LEN),))

#: The Python code `Stream` (the per-sample path of `Navigator.feed`) mirrors besides the filter
#: (`MIRRORED`) and the footfall decisions (`MIRRORED_FOOTFALL`): the gate's rules for an
#: in-order sample, the detector's window statistic, the gait's counting, the navigator's
#: per-sample route.
MIRRORED_STREAM = (
    ("input_gate.py", "InputGate.check"), ("input_gate.py", "InputGate._admit"),
    ("detectors.py", "_terms_of_sample"), ("detectors.py", "_statistic_from_sums"),
    ("detectors.py", "StreamingDetector.update"), ("gait.py", "GaitEstimator.update"),
    ("pipeline.py", "Navigator._navigate"), ("pipeline.py", "Navigator._navigate_decided"))
STREAM_FINGERPRINT = "208777b2f34aefef"  # the same for `MIRRORED_STREAM`
#: `Navigator.feed` / `push` per sample (`Stream`): "c" or "python" (also "python" where the
#: filter, the footfall decisions or the gyro ceilings (the stream's clip flags) are not
#: compiled).
STREAM_BACKEND = ("c" if BACKEND == CEILING_BACKEND == FOOTFALL_BACKEND == "c" and _part_backend(
    "Stream", MIRRORED_STREAM, STREAM_FINGERPRINT, (("STREAM_MISC_LEN", _X_LEN),)) == "c"
    else "python")


def available() -> bool:
    """True when `Navigator.run` uses the compiled kernel."""
    return BACKEND == "c"


def params(ekf, max_gap_s: float, zaru: bool, tilt_cos_min: float = -2.0,
           tilt_ref_max_s: float = 0.0) -> np.ndarray:
    """The kernel's parameter vector for a `ZuptEkf` (layout P_* of _kernel.c); the tilt test
    of `Navigator._step` (cos of its largest angle, -2 = off; the reference's lifetime, s)."""
    out = np.zeros(_PARAMS_LEN)
    out[0:9] = (ekf.n, 1.0 if ekf._invariant else 0.0, ekf.zupt_var, ekf.zupt_correlation_s,
                ekf.gyro_scale_var, ekf.stance_velocity_var, 1.0 if zaru else 0.0,
                ekf.zaru_var, max_gap_s)
    out[9:9 + ekf.n] = ekf._q_rate
    out[_P_GATE] = ekf.innovation_gate
    out[_P_TILT_COS], out[_P_TILT_MAX_S] = tilt_cos_min, tilt_ref_max_s
    out[_P_ROLL_VAR] = ekf.roll_lever_var
    return out


def strapdown_velocities(ekf, t_last: float, max_gap_s: float, t, gyros, accels, first: int,
                         last: int):
    """`pipeline.Navigator._strapdown_velocities` past its navigating test, in the kernel: the
    NED velocities (m/s, a flat list, 3 per row) the strapdown from ``ekf``'s state reaches at
    the rows first..last (times ``t`` s, the first step from ``t_last``; rows of 3 rad/s and
    m/s^2), or None if a step is not in (0, ``max_gap_s``]; the same numbers as
    `ekf.ZuptEkf.strapdown_velocities`. ``ekf`` is not changed."""
    state = (*ekf.q, *ekf.vel, *ekf.bg, *ekf.ba, *ekf._w_prev, *ekf._f_nav_prev,
             ekf.gravity_m_s2)
    return _kernel.strapdown(state, t_last, max_gap_s, t, gyros, accels, first, last)


def _pack(ekf, t_last: float, stance: bool, tilt) -> np.ndarray:
    s = np.zeros(_STATE_LEN)  # every slot set (slot 71 is unused: zero, not stale memory)
    s[_Q:_Q + 4] = ekf.q
    s[_V:_V + 3] = ekf.vel
    s[_P:_P + 3] = ekf.pos
    s[_BG:_BG + 3] = ekf.bg
    s[_BA:_BA + 3] = ekf.ba
    s[_WPREV:_WPREV + 3] = ekf._w_prev
    s[_FBPREV:_FBPREV + 3] = ekf._f_body_prev
    s[_FNPREV:_FNPREV + 3] = ekf._f_nav_prev
    s[_ZUPTS], s[_ZUPTED] = ekf._zupts_in_stance, 1.0 if ekf._zupted else 0.0
    s[_STRIDE_OK] = 0.0 if ekf._stride_s is None else 1.0
    s[_STRIDE] = 0.0 if ekf._stride_s is None else ekf._stride_s
    s[_LASTDT] = ekf._last_dt_s
    s[_QTURN_OK] = 0.0 if ekf._q_at_last_stance is None else 1.0
    s[_QTURN:_QTURN + 4] = (0.0,) * 4 if ekf._q_at_last_stance is None else ekf._q_at_last_stance
    s[_TLAST], s[_STEPS], s[_STANCE] = t_last, 0.0, 1.0 if stance else 0.0
    s[_LASTSF:_LASTSF + 3] = ekf.last_specific_force_nav_m_s2
    s[_GRAVITY] = ekf.gravity_m_s2
    s[_SINCEZ] = ekf._since_zupt_s
    s[_KICKS:_KICKS + 6] = ekf._kicks
    s[_KICKCOV:_KICKCOV + 3] = ekf._kick_cov
    s[_TILT:_TILT + 7], s[_TREJ] = tilt, 0.0
    s[_TURNS:_TURNS + 3] = ekf._turns
    s[_HEADM:_HEADM + 3] = ekf._heading_moment
    s[_CLIPH] = ekf._clip_heading_var
    s[_ROLL:_ROLL + 3] = ekf._roll
    s[_ROLLU:_ROLLU + 2] = ekf._roll_u
    s[_HBDROP] = ekf._heading_bias_dropped
    return s


def _unpack(ekf, s: np.ndarray, cov: np.ndarray) -> None:
    v = s.tolist()
    ekf.q = tuple(v[_Q:_Q + 4])
    ekf.vel, ekf.pos = tuple(v[_V:_V + 3]), tuple(v[_P:_P + 3])
    ekf.bg, ekf.ba = tuple(v[_BG:_BG + 3]), tuple(v[_BA:_BA + 3])
    ekf._w_prev, ekf._f_body_prev = tuple(v[_WPREV:_WPREV + 3]), tuple(v[_FBPREV:_FBPREV + 3])
    ekf._f_nav_prev = tuple(v[_FNPREV:_FNPREV + 3])
    ekf._zupts_in_stance, ekf._zupted = int(v[_ZUPTS]), v[_ZUPTED] != 0.0
    ekf._stride_s = v[_STRIDE] if v[_STRIDE_OK] else None
    ekf._last_dt_s = v[_LASTDT]
    ekf._q_at_last_stance = tuple(v[_QTURN:_QTURN + 4]) if v[_QTURN_OK] else None
    ekf.last_specific_force_nav_m_s2 = tuple(v[_LASTSF:_LASTSF + 3])
    ekf._since_zupt_s = v[_SINCEZ]
    ekf._kick_cov = tuple(v[_KICKCOV:_KICKCOV + 3])  # the kicks themselves: booked in Python
    ekf._turns = v[_TURNS:_TURNS + 3]
    ekf._heading_moment = tuple(v[_HEADM:_HEADM + 3])
    ekf._clip_heading_var = v[_CLIPH]
    ekf._roll, ekf._roll_u = v[_ROLL:_ROLL + 3], v[_ROLLU:_ROLLU + 2]
    ekf._heading_bias_dropped = v[_HBDROP]
    ekf.cov = cov  # a new array: callers may hold the previous one


def run_rows(ekf, par, t_last, stance, arrays, start, stop, outs,
             tilt=(0.0, 0.0, 1.0, -np.inf, 0.0, 0.0, 0.0), stance_velocity=None):
    """Navigate rows ``start`` .. ``stop - 1`` of ``arrays`` (t (N,), gyro (N, 3),
    accel (N, 3) float64; ok, stance decisions, gyro-clipped-any (N,) bool) with the kernel,
    writing each row's position, velocity, quaternion, gyro bias, the (N, 3, 3) attitude,
    velocity and position covariance blocks and, if ``outs[7]`` is not None, the full
    covariance into ``outs`` (preallocated, C-contiguous float64). Rejected rows repeat the
    last state. Stops before the first accepted row that is clipped, follows a gap or has a
    ZUPT above the innovation gate (``ekf.innovation_gate``; state as before that row), or,
    invariant, a stance row with a non-zero ``stance_velocity`` ((N, 3) float64 m/s, the ZUPT's
    measurement; None: zero).

    ``t_last``, ``stance``: the time and the stance decision of the last navigated sample;
    ``tilt``: the tilt test's state of `Navigator._step` (`Navigator._tilt`, 7 floats).
    Updates ``ekf`` in place; returns (first row not done, t_last, stance, samples navigated,
    the tilt test's state, stance samples it gave no ZUPT).
    """
    state = _pack(ekf, t_last, stance, tilt)
    cov = np.array(ekf.cov, dtype=float, order="C")
    end = _kernel.run(state, cov, par, *arrays, start, stop, *outs, stance_velocity)
    _unpack(ekf, state, cov)
    steps = int(state[_STEPS])
    t_out = float(state[_TLAST])
    tilt_out = tuple(state[_TILT:_TILT + 7].tolist())
    return end, t_out, bool(state[_STANCE]), steps, tilt_out, int(state[_TREJ])



# Footfall detector state layout, as in _kernel.c (FI_*, FF_*).
_FI_LEN, _FF_LEN, _FI_ONS0, _FI_CAP = 25, 7, 16, 20


def _footfall_state(ft):
    """The kernel's footfall state of ``ft`` (`detectors.FootfallThreshold` and its
    `DurationFilter`): (int state (FI_*), float state (FF_*), [low_i, low_v, high_i, high_v]
    ring buffers of capacity max_horizon + 2)."""
    d = ft.durations
    cap = ft.max_horizon + 2
    si = np.zeros(_FI_LEN, dtype=np.int64)
    si[:16] = (ft.max_horizon, ft.stand, ft.horizon, ft.learn_until, ft.stance_samples,
               1 if d.in_stance else 0, d.run, d.since_swing_start, d.min_stance, d.min_swing,
               d.max_flicker, ft.count, ft.period, ft.min_period, ft.max_period,
               len(ft._onsets))
    si[_FI_ONS0:_FI_ONS0 + len(ft._onsets)] = list(ft._onsets)
    si[_FI_CAP] = cap
    si[_FI_CAP + 2], si[_FI_CAP + 4] = len(ft._low_i), len(ft._high_i)
    sf = np.array([ft.floor, ft.k, ft.rho, ft.contrast, ft.inv_sw2, ft.strides,
                   ft.last_threshold], dtype=float)
    rings = []
    for idx, val in ((ft._low_i, ft._low_v), (ft._high_i, ft._high_v)):
        ri, rv = np.zeros(cap, dtype=np.int64), np.zeros(cap)
        ri[:len(idx)], rv[:len(val)] = list(idx), list(val)
        rings += [ri, rv]
    return si, sf, rings


def _footfall_restore(ft, si, sf, rings) -> None:
    """Write the kernel's footfall state (`_footfall_state`) back into ``ft``."""
    d = ft.durations
    cap = si[_FI_CAP]
    v = si.tolist()
    ft.horizon, ft.learn_until, ft.stance_samples = v[2], v[3], v[4]
    d.in_stance, d.run, d.since_swing_start = bool(v[5]), v[6], v[7]
    ft.count, ft.period = v[11], v[12]
    ft._onsets.clear()
    ft._onsets.extend(v[_FI_ONS0:_FI_ONS0 + v[15]])
    for (ri, rv), head, n, (dq_i, dq_v) in (
            ((rings[0], rings[1]), v[_FI_CAP + 1], v[_FI_CAP + 2], (ft._low_i, ft._low_v)),
            ((rings[2], rings[3]), v[_FI_CAP + 3], v[_FI_CAP + 4], (ft._high_i, ft._high_v))):
        pos = (head + np.arange(n)) % cap
        dq_i.clear()
        dq_i.extend(ri[pos].tolist())
        dq_v.clear()
        dq_v.extend(rv[pos].tolist())
    ft.last_threshold = float(sf[6])


def footfall_decide(ft, stats, w2s) -> np.ndarray:
    """`detectors.FootfallThreshold.decide` in the kernel: stance decisions (N,) bool for the
    statistics and |w|^2 (rad^2/s^2) of consecutive samples (float64 arrays), advancing ``ft``
    and its `DurationFilter` exactly as the Python loop does."""
    si, sf, rings = _footfall_state(ft)
    stats = np.ascontiguousarray(stats, dtype=float)
    out = np.empty(stats.shape[0], dtype=bool)
    _kernel.footfall(si, sf, *rings, stats, np.ascontiguousarray(w2s, dtype=float), out)
    _footfall_restore(ft, si, sf, rings)
    return out


def _ceiling_state(gate, cap: int, refuted: float, slack: float):
    """The kernel's state of ``gate.ceilings`` (`input_gate.GyroCeiling`, window capacity
    ``cap`` rows): int state (3, CI_*), float state (3 CF_* and the shared CG_*), levels
    (3, 2, CL_MAX), window times and |rates| (3, cap)."""
    ceils = gate.ceilings
    si = np.zeros((3, _CI_LEN), dtype=np.int64)
    sf = np.zeros(3 * _CF_LEN + _CG_LEN)
    lev = np.zeros((3, 2, _CL_MAX))
    wt, wv = np.zeros((3, cap)), np.zeros((3, cap))
    for a, c in enumerate(ceils):
        c0, c1 = c.ceiling
        si[a] = (-1 if c.sign is None else c.sign, c.done, c.candidate is not None,
                 c0 is not None, c1 is not None, len(c.levels[0]), len(c.levels[1]), 0,
                 len(c.window))
        sf[a * _CF_LEN:(a + 1) * _CF_LEN] = (
            c.min_rad_s, c.tol, c.flat_s, 0.0 if c0 is None else c0, 0.0 if c1 is None else c1,
            c.before, 0.0 if c.candidate is None else c.candidate)
        for s in (0, 1):
            lev[a, s, :len(c.levels[s])] = c.levels[s]
        if c.window:
            wt[a, :len(c.window)], wv[a, :len(c.window)] = zip(*c.window, strict=True)
    sf[3 * _CF_LEN:] = (gate.gyro_range_rad_s, gate.gyro_clip_shared_band, refuted, slack,
                        ceils[0].band, gate.gyro_peak_rad_s)
    return si, sf, lev, wt, wv


def _ceiling_restore(gate, si, sf, lev, wt, wv) -> None:
    """Write the kernel's ceiling state (`_ceiling_state`) back into ``gate.ceilings`` (and
    the gate's largest |rate| so far, `InputGate.gyro_peak_rad_s`)."""
    v, f = si.tolist(), sf.tolist()
    gate.gyro_peak_rad_s = f[-1]
    for a, c in enumerate(gate.ceilings):
        sa, fa = v[a], f[a * _CF_LEN:(a + 1) * _CF_LEN]
        c.sign = None if sa[0] < 0 else sa[0]
        c.done = bool(sa[1])
        c.candidate = fa[6] if sa[2] else None
        c.ceiling[0] = fa[3] if sa[3] else None
        c.ceiling[1] = fa[4] if sa[4] else None
        for s in (0, 1):
            c.levels[s][:] = lev[a, s, :sa[5 + s]].tolist()
        c.before = fa[5]
        head, size = sa[7], sa[8]
        c.window.clear()
        c.window.extend(zip(wt[a, head:head + size].tolist(), wv[a, head:head + size].tolist(),
                            strict=True))


def ceiling_flags(gate, gyro, t, prev, refuted: float, slack: float) -> np.ndarray:
    """`input_gate.InputGate._ceiling_flags_python` in the kernel: the gyro clip flags (M, 3)
    bool of M accepted samples (gyro (M, 3) rad/s, t (M,) s, prev (M, 3) the |gyro| rad/s of
    the sample before each, zeros below the minimum rate), advancing ``gate.ceilings`` exactly
    as the Python loop does. ``refuted``, ``slack``: `input_gate.CEILING_REFUTED`,
    `input_gate.FLAT_SLACK`."""
    t = np.ascontiguousarray(t, dtype=float)
    m = t.shape[0]
    cap = max(len(c.window) for c in gate.ceilings) + m
    si, sf, lev, wt, wv = _ceiling_state(gate, cap, refuted, slack)
    out = np.empty((m, 3), dtype=bool)
    _kernel.ceilings(si, sf, lev, wt, wv, cap, np.ascontiguousarray(gyro, dtype=float), t,
                     np.ascontiguousarray(prev, dtype=float), out)
    _ceiling_restore(gate, si, sf, lev, wt, wv)
    return out


def row_sigmas(t, aligned, pcov, pos, row, dirs, rates, footfalls, table, nav_start_t,
               path_bound, arw_rad_per_sqrt_s, initial_heading_sigma_rad,
               gyro_bias_sigma_rad_s):
    """`pipeline.Navigator._sigmas_rows` in the kernel, one pass over the N rows: t (N,) s,
    aligned (N,) bool, pcov (N, 3, 3) m^2, pos (N, 3) m NED, row (N,) the index of each row's
    gait estimate in dirs (V, 2) (walking direction, north and east) and rates (V,) (the ZUPT
    rate k, m^2/s), footfalls (N,) the row into ``table`` (`PathBound.table`, or None before
    navigation starts) of ``path_bound``; the bound's ARW (rad/sqrt(s)), initial heading sigma
    (rad) and vertical gyro bias sigma (rad/s). Returns ((par, perp, a_par, a_perp), direction
    (N, 2)), the same numbers as the numpy rows."""
    n = t.shape[0]
    consts = np.array([nav_start_t, path_bound._t0, path_bound._p0[0], path_bound._p0[1],
                       arw_rad_per_sqrt_s, initial_heading_sigma_rad, gyro_bias_sigma_rad_s,
                       0.0 if table is None else 1.0], dtype=float)
    tab = np.zeros((0, 8)) if table is None else np.ascontiguousarray(table, dtype=float)
    out = [np.empty(n) for _ in range(4)]
    direction = np.empty((n, 2))
    f8 = (np.ascontiguousarray(a, dtype=float) for a in (t, pcov, pos, dirs, rates))
    t, pcov, pos, dirs, rates = f8
    _kernel.sigmas(consts, t, np.ascontiguousarray(aligned, dtype=bool), pcov, pos,
                   np.ascontiguousarray(row, dtype=np.int64), dirs, rates,
                   np.ascontiguousarray(footfalls, dtype=np.int64), tab, *out, direction)
    return tuple(out), direction


# Per-sample stream layout, as in _kernel.c (X_*, R_*).
(_X_GT, _X_ACC, _X_BLOCK, _X_CAND, _X_GH, _X_AH, _X_AR, _X_JMIN, _X_W, _X_DLEN, _X_DHEAD,
 _X_G, _X_INVSA2, _X_INVSW2, _X_LASTSTAT, _X_WAS, _X_ENDT_OK, _X_ENDT, _X_ONSET_OK, _X_MERGE,
 _X_GSAMP, _X_GSTANCE, _X_HN, _X_HHEAD, _X_DEC, _X_HIST) = range(26)
_X_PREV = _X_HIST + 12
_X_CMIN, _X_GR, _X_WCAP = _X_PREV + 3, _X_PREV + 4, _X_PREV + 5
_CEIL_SPARE = 4096  # window rows beyond the longest one when the stream takes the ceilings
#: `Stream.feed` / `Stream.navigate` results: the sample done; Python takes it (nothing done);
#: done but the gait update is Python's; the gate's rules are Python's (nothing done); the
#: detector done, the filter step Python's (a gated ZUPT).
#: The gate clipped the gyro (counted; `PeakRepair` holds the sample: Python).
STREAM_DONE, STREAM_PYTHON, STREAM_GAIT, STREAM_GATE, STREAM_DECIDED = 0, 1, 2, 3, 5
STREAM_CLIPPED = 6
#: The results of a sample the gate rejected (counted in ``gate.rejections``): the reason.
STREAM_REJECTIONS = {7: "non_finite", 8: "time_not_increasing", 9: "beyond_hard_limit"}


def state_sigmas(pv, cov, t, consts, dir_n, dir_e, k, table, row):
    """(sigma_par, sigma_perp, analytic sigma_par, sigma_perp), m, of a `Stream` sample
    (`pipeline.Navigator._sigmas`; NaN as ``math.nan``): ``pv``, ``cov`` the bytearrays of
    `_kernel.Stream.snapshot` (position and velocity, covariance), ``t`` its time (s),
    ``consts`` (SG_*, float64), the walking direction, the ZUPT rate k (m^2/s), the path
    bound's accumulators (`PathBound` buffer (F, 8)) and the footfall ``row``."""
    return _kernel.state_sigmas(pv, cov, t, consts, dir_n, dir_e, k, table, row)


class Stream:
    """`pipeline.Navigator.feed`'s compiled path: the per-sample state of the filter (as
    `run_rows` packs it), the footfall detector, the gait's counting and the input gate's clock,
    in arrays shared with `_kernel.Stream` (``c``: its ``feed(t, gyro, accel)`` and
    ``navigate``, results ``STREAM_*``). Built from the Python objects when the navigator takes
    the compiled path, written back into them by `sync_filter`, `take_gait_counts`,
    `restore_detector` and `history` when it leaves it."""

    def __init__(self, ekf, par, t_last, stance, tilt, detector, gate, gait, jump_min_s,
                 block_next, refuted, slack):
        self.n = ekf.n
        self.state = _pack(ekf, t_last, stance, tilt)
        self.cov = np.array(ekf.cov, dtype=float, order="C").reshape(-1)
        p = detector.p
        w = p.window_samples
        self.terms = np.zeros((w, 6))
        buf = list(detector.buffer)
        if buf:
            self.terms[:len(buf)] = buf
        self.fi, self.ff, self.rings = _footfall_state(detector.footfall)
        x = self.x = np.zeros(_X_LEN)
        x[_X_CMIN], x[_X_GR] = gate.gyro_clip_min_rad_s, gate.gyro_range_rad_s
        x[_X_GH], x[_X_AH] = gate.gyro_hard_limit_rad_s, gate.accel_hard_limit_m_s2
        x[_X_AR], x[_X_JMIN] = gate.accel_range_m_s2, jump_min_s
        x[_X_W], x[_X_DLEN], x[_X_DHEAD] = w, len(buf), 0
        x[_X_G] = p.gravity_m_s2
        x[_X_INVSA2] = 1.0 / (p.accel_sigma_m_s2 * p.accel_sigma_m_s2)
        x[_X_INVSW2] = 1.0 / (p.gyro_sigma_rad_s * p.gyro_sigma_rad_s)
        x[_X_LASTSTAT] = detector.last_statistic
        x[_X_MERGE] = gait.merge_gap_s
        self.set_gait(gait)
        self._ceiling_consts = (refuted, slack)
        cap = max(len(c.window) for c in gate.ceilings) + _CEIL_SPARE
        x[_X_WCAP] = cap
        self.ceil = _ceiling_state(gate, cap, refuted, slack)
        self.load_gate(gate, block_next)
        self.c = _kernel.Stream(par, self.state, self.cov, x, self.terms, self.fi, self.ff,
                                *self.rings, gate, gate._recent.append, gate.t_last_s,
                                *self.ceil)

    def load_gate(self, gate, block_next) -> bool:
        """Take the gate's clock, learnt gyro ceilings and last |gyro| (after Python checked a
        sample with them, `restore_gate`; ``block_next``: the accepted count at which
        `InputGate._end_block` runs next). False if a ceiling's window is beyond the buffers
        (then the stream must be left, the gate keeping its state)."""
        x = self.x
        cap = int(x[_X_WCAP])
        if any(len(c.window) > cap for c in gate.ceilings):
            return False
        x[_X_GT], x[_X_ACC], x[_X_BLOCK] = gate.t_last_s, gate.accepted, block_next
        x[_X_CAND] = 0.0 if gate._candidate is None else 1.0
        x[_X_PREV:_X_PREV + 3] = gate._prev_abs_gyro
        if hasattr(self, "c"):
            for held, new in zip(self.ceil, _ceiling_state(gate, cap, *self._ceiling_consts),
                                 strict=True):
                held[...] = new
            self.c.set_clock(gate.t_last_s)
        return True

    def restore_gate(self, gate) -> None:
        """Write the learnt gyro ceilings and, if the gate's clock is the one the stream left
        (not restarted since), the last |gyro| into ``gate``."""
        _ceiling_restore(gate, *self.ceil)
        if gate.t_last_s is self.c.clock():
            prev = tuple(self.x[_X_PREV:_X_PREV + 3].tolist())
            gate._prev_abs_gyro = (0.0, 0.0, 0.0) if prev == (0.0, 0.0, 0.0) else prev

    def set_gait(self, gait) -> None:
        """The `GaitEstimator` fields its counting case reads (after Python updated it)."""
        x = self.x
        x[_X_WAS] = 1.0 if gait._was_stance else 0.0
        x[_X_ENDT_OK] = 0.0 if gait._end_t is None else 1.0
        x[_X_ENDT] = 0.0 if gait._end_t is None else gait._end_t
        x[_X_ONSET_OK] = 0.0 if gait._onset_t is None else 1.0

    def take_gait_counts(self, gait) -> None:
        """Add the samples counted here to ``gait`` (`GaitEstimator.update`'s counts)."""
        x = self.x
        gait.samples += int(x[_X_GSAMP])
        gait.stance_samples += int(x[_X_GSTANCE])
        x[_X_GSAMP] = x[_X_GSTANCE] = 0.0

    @property
    def decision(self) -> bool:
        """The detector's decision for the last sample."""
        return self.x[_X_DEC] != 0.0

    @property
    def stance(self) -> bool:
        """The stance decision of the last navigated sample."""
        return self.state[_STANCE] != 0.0

    @property
    def position(self) -> tuple:
        return float(self.state[_P]), float(self.state[_P + 1])

    def sync_filter(self, ekf):
        """Write the filter state into ``ekf``; returns (t_last, stance, samples navigated and
        stance samples the tilt test refused since the last call, the tilt test's state)."""
        s = self.state
        _unpack(ekf, s, self.cov.reshape(self.n, self.n).copy())
        steps, refused = int(s[_STEPS]), int(s[_TREJ])
        s[_STEPS] = s[_TREJ] = 0.0
        return (float(s[_TLAST]), bool(s[_STANCE]), steps, refused,
                tuple(s[_TILT:_TILT + 7].tolist()))

    def restore_detector(self, detector) -> None:
        """Write the detector's window and footfall state into ``detector``."""
        x = self.x
        w, n, head = int(x[_X_W]), int(x[_X_DLEN]), int(x[_X_DHEAD])
        rows = self.terms[[(head + j) % w for j in range(n)]].tolist()
        detector.buffer.clear()
        detector.buffer.extend(tuple(r) for r in rows)
        detector.last_statistic = float(x[_X_LASTSTAT])
        _footfall_restore(detector.footfall, self.fi, self.ff, self.rings)

    def history(self) -> list:
        """The samples navigated here, at most the last 3, as `PeakRepair.history` holds them:
        (t, gyro, None); then forgotten."""
        x = self.x
        n, head = int(x[_X_HN]), int(x[_X_HHEAD])
        out = []
        for j in range(n):
            e = _X_HIST + 4 * ((head + j) % 3)
            t, g0, g1, g2 = x[e:e + 4].tolist()
            out.append((t, (g0, g1, g2), None))
        x[_X_HN] = x[_X_HHEAD] = 0.0
        return out
