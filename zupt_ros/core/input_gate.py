"""The input gate: the one set of rules deciding which IMU samples navigation uses.

`Navigator` (``push`` / ``feed`` / ``run``), the ROS node and the bag replay all pass their
samples through an `InputGate`, so the same input is accepted or rejected alike everywhere and
counted under the same reasons (`REJECTION_REASONS`):

- ``invalid_stamp``: a header stamp at or before 0 ns, or a nanosec field >= 1e9 (header rules:
  node and replay, which see ROS header stamps);
- ``frame_id_changed``: a frame id other than the stream's (the first valid message's);
- ``non_finite``: NaN or inf in the time, the angular rate or the specific force;
- ``time_not_increasing``: a time not after the last accepted sample's (a repeat, or a step
  back by at most the jump threshold: a reordered message, a second publisher);
- ``time_outlier``: a time more than the jump threshold (`jump_threshold_s`) before or after the
  last accepted sample's: an outlier stamp, rejected alone;
- ``time_jump_start``: samples of a confirmed jump's run that were not held (none: the first
  `JUMP_CONFIRM_SAMPLES` - 1 samples of a run are held as outliers until the jump is
  confirmed, then accepted, before the confirming sample, either way: `check`: `replayed`;
  `check_batch`: the rows of the call, and in `replayed` those held in an earlier call,
  returned as outliers there; a jump loses nothing; the key is kept);
- ``beyond_hard_limit``: an axis beyond ``imu.gyro_hard_limit_rad_s`` /
  ``imu.accel_hard_limit_m_s2`` (physically impossible for the sensor: a bus or decoding error);
- ``rate_unknown``: samples a caller discarded because their stamps gave no plausible rate
  (`RATE_LIMITS_HZ`), counted through `InputGate.discard`.

Saturation is not a rejection: an axis at or beyond the sensor's full scale
(``imu.gyro_range_rad_s``, ``imu.accel_range_m_s2``) is accepted and flagged as clipped on that
axis, counted per axis (`CLIP_KEYS`). The true value was at least the clipped one; the gyro
flags go to the navigator, which reconstructs the clipped peak (`clip_repair`).

A gyro ceiling is also found without the range (`GyroCeiling`, per axis and sign): a flat top
is a stretch of consecutive samples above ``imu.gyro_clip_min_deg_s``, entered from below,
whose spread stays within ``imu.gyro_clip_tolerance`` of the rate for ``imu.gyro_clip_flat_ms``
(less `FLAT_SLACK`, stamp jitter), and that no later rate of its excursion (the samples above
the minimum, one sign) exceeds by more than the tolerance. The stretch is the flattest one
ending at each sample, not the one from the excursion's first sample above it: a compensated
output wanders over its flat top (the Koroglu 3DM-GX5's by 0.6 % within one top), so a top's
first sample may lie outside the band of the rest. One flat top makes its level the axis's
ceiling (`CEILING_TOPS`), at the end of its excursion; from then
on a sample at or above ceiling * (1 - ``imu.gyro_clip_band``) is clipped (default: the
tolerance; a compensated output's partly clipped samples lie up to 3 % lower, config.py). A
gyro has one full scale for its three axes and both signs (one range setting per device):
the largest |rate| of any axis and sign so far (`InputGate.gyro_peak_rad_s`) beyond
`CEILING_REFUTED` times a learnt ceiling refutes it (learning starts again), checked before
each sample is flagged and after a ceiling is learnt, so a level learnt below a rate already
seen never flags a sample (a walk's rounded 286-318 deg/s tops after 430-460 deg/s swings,
Koroglu 32). A
plateau below the peak of its swing (a foot turning at a steady rate, then faster) or a
smooth peak is not a flat top: a sensor clips at the top of the swing.

One full scale (``imu.gyro_clip_shared_band`` > 0): a MEMS gyro has one range setting for its
three axes, so once any axis and sign has a learnt ceiling, a sample on every axis and sign at
or above the lowest learnt ceiling * (1 - band) is clipped too
(`InputGate.shared_clip_level_rad_s`), where that axis and sign has no ceiling of its own (a
learnt ceiling measures its own channel's level): the other axes' clip levels differ from the
learnt one by the per-axis sensitivity calibration and the cross-axis terms of a compensated
output. There only a flat step is clipped: a sample within ``imu.gyro_clip_tolerance`` of the
accepted sample before it (a clipped top is flat: the Koroglu runs' x- tops of 1-3 samples at
about 494 deg/s differ by 0.06-0.2 % from step to step; a smooth peak passing the level, 450
-> 496 -> 470, is not). Causal, so the first sample of each top is navigated as read.

Time base (header rules): stamps in integer ns become seconds since the epoch, the first valid
stamp: ``(stamp_ns - epoch_ns) / 1e9``, exact to the ns for epoch-based stamps. Rebase: when a
time jump is confirmed while the time line it leaves holds fewer than `JUMP_CONFIRM_SAMPLES`
accepted samples (a bogus first stamp: 1 ns, an hour early), that line was the outlier: the
epoch moves to the stamp of the new line's first sample (the first held one: its time
becomes 0, the held samples and the confirming one are timed from it; `rebased` /
`rebase_rows` (the new line's first row of the call) and `rebased_t` tell the caller, whose
navigation restarts there), so times, the navigation start and durations count on the real
time line, not from the bogus stamp.

Time jumps: `JUMP_CONFIRM_SAMPLES` consecutive out-of-timeline samples whose times follow each
other (steps in (0, threshold / 10]) are a jump, not outliers: the last of them is accepted,
counted in ``time_jumps``, and the ones before it (held: `check` keeps their values, at most
`JUMP_CONFIRM_SAMPLES` - 1) move from ``time_outlier`` to the accepted, before it, as the
start of the new time line; `jump` says which way for the caller, `jump_rows` gives the first
row of the new line in a batch. Forward, a
jump is a gap (the navigator's gap rules apply). Backward (a restarted
driver, a looped bag) the navigator re-initialises at the new line's first sample, if
``reset_on_time_jump`` (the
``input.reset_on_time_jump`` parameter); if not, the samples keep being rejected (unless the
line left holds fewer than `JUMP_CONFIRM_SAMPLES` samples: a bogus first stamp in the future
does not lock the stream out). Threshold:
max(`JUMP_MIN_S`, `JUMP_PERIODS` periods of the learned rate): no real IMU is late by a whole
second or 100 samples, and 10 samples (25 ms at 400 Hz) confirm a jump long before a stance
(about 0.2 s) passes, while one or a few corrupt stamps never make 10 mutually consistent ones.

Interleaving (two publishers on one topic): `interleaving` is a reason (str) or None, judged
over blocks of `INTERLEAVE_BLOCK` accepted samples: more than `INTERLEAVE_BACK_FRACTION` of the
block's timed samples step back (``time_not_increasing``), or the block's accepted rate exceeds
`INTERLEAVE_RATE_RATIO` x ``reference_rate_hz`` (the rate the navigator works at, when set).
Entries into that state are counted in ``interleaving_detections``.

Sample rate: `estimate_rate_hz`, the reciprocal of the median positive time step, everywhere a
rate is inferred from stamps (robust to gaps, outlier stamps and dropped repeats).

Bunched stamps (`short_step_fraction`, a diagnostic, not a rejection): an IMU samples on its own
clock, so two samples are never closer than a period; a step below `SHORT_STEP_PERIODS` of the
period is a stamp taken at delivery, not at sampling (a driver that reads its serial / USB
buffer in packets and stamps each message on arrival: steps of ~0, ..., 0, one packet). The
navigation integrates every step as stamped, so such stamps cost accuracy even though their
sum is right: packets of 10 ms cost the x-io short walk 0.07 -> 0.17-0.68 m closure (packets
of 4 at 400 Hz, by the packet phase), OpenShoe 0.50 -> 2.6-7.7 m (8 at 820 Hz)
(`bench/rate_robustness.py`, variant ``burst``). Above `STAMP_BUNCHING_WARN` of the
steps the node's diagnostics warn and the replay summary says so (``short_step_fraction``).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from zupt_ros.core import kernel

#: Every rejection reason, in the order the rules are applied.
REJECTION_REASONS = ("invalid_stamp", "frame_id_changed", "non_finite", "time_not_increasing",
                     "time_outlier", "time_jump_start", "beyond_hard_limit", "rate_unknown")
#: Per-axis counters of accepted samples at or beyond the sensor's full scale.
CLIP_KEYS = ("clipped_gyro_x", "clipped_gyro_y", "clipped_gyro_z",
             "clipped_accel_x", "clipped_accel_y", "clipped_accel_z")
#: Plausible IMU sample rates (Hz); an estimate outside them comes from garbage stamps.
RATE_LIMITS_HZ = (1.0, 10000.0)
#: Accepted samples whose stamps give the rate a navigator works at, when it is not configured
#: (the node and `Navigator.run` alike, so both settle on the same rate for the same input).
RATE_ESTIMATE_SAMPLES = 20
#: Accepted times kept for `InputGate.rate_hz`.
RATE_WINDOW_SAMPLES = 1000

#: Smallest time jump (s), and in sample periods of the learned rate (the larger applies).
JUMP_MIN_S = 1.0
JUMP_PERIODS = 100
#: Consecutive, mutually consistent out-of-timeline samples that confirm a time jump.
JUMP_CONFIRM_SAMPLES = 10
#: Interleaving test: block length (accepted samples), fraction of backward steps, rate ratio.
INTERLEAVE_BLOCK = 400
INTERLEAVE_BACK_FRACTION = 0.1
INTERLEAVE_RATE_RATIO = 1.5

#: A step shorter than this many periods is not a sampling step (`short_step_fraction`).
SHORT_STEP_PERIODS = 0.5
#: Share of short steps from which the stamps count as bunched: a quarter lies between the
#: share of uniform +-half-period jitter (1/8 of the steps) and that of packets of two
#: samples stamped on arrival (1/2; packets of n: (n - 1) / n).
STAMP_BUNCHING_WARN = 0.25

_NS_PER_S = 1_000_000_000
_KERNEL_MIN_ROWS = 16  # high-rate rows from which `_ceiling_flags` calls the kernel
_ZERO3 = (0.0, 0.0, 0.0)
_CODE = {name: i + 1 for i, name in enumerate(REJECTION_REASONS)}  # 0 = accepted


def estimate_rate_hz(t_s, span_samples: int = 10) -> float:
    """Sample rate (Hz) from time stamps (s): 1 / the median over the stamps of the mean step
    across ``span_samples`` samples; NaN when no span has a positive length.

    Jitter (steps of nearly zero, then of two periods, as from a driver that delivers in
    bursts) averages out within a span, which a median of single steps does not do; a gap
    or a single outlier stamp spoils only the spans containing it. Exact repeats of a stamp
    (one sample delivered twice) are one sample."""
    t = np.asarray(t_s, dtype=float).reshape(-1)
    if t.size < 2:
        return math.nan
    t = t[np.concatenate(([True], np.diff(t) != 0.0))]
    if t.size < 2:
        return math.nan
    k = min(span_samples, t.size - 1)
    steps = (t[k:] - t[:-k]) / k
    steps = steps[steps > 0]
    if steps.size == 0:
        return math.nan
    return float(1.0 / np.median(steps))


def short_steps(steps_s, rate_hz: float) -> tuple[int, int]:
    """(steps shorter than `SHORT_STEP_PERIODS` / ``rate_hz``, positive steps) among the time
    steps ``steps_s`` (s; zero or negative ones are not counted); (0, 0) without a finite
    positive rate."""
    steps = np.asarray(steps_s, dtype=float).reshape(-1)
    if not (rate_hz > 0.0 and math.isfinite(rate_hz)):
        return 0, 0
    steps = steps[steps > 0.0]
    return int(np.count_nonzero(steps < SHORT_STEP_PERIODS / rate_hz)), int(steps.size)


def short_step_fraction(t_s, rate_hz: float | None = None) -> float:
    """Share of the positive steps between consecutive times ``t_s`` (s) shorter than
    `SHORT_STEP_PERIODS` sample periods (``rate_hz``; default `estimate_rate_hz` of the
    times): stamps taken at delivery rather than at sampling (module docstring). NaN without
    two increasing times."""
    t = np.asarray(t_s, dtype=float).reshape(-1)
    if t.size < 2:
        return math.nan
    rate = estimate_rate_hz(t) if rate_hz is None else rate_hz
    short, total = short_steps(np.diff(t), rate)
    return short / total if total else math.nan


def bunched_stamps_warning(fraction) -> str | None:
    """The warning for a `short_step_fraction` above `STAMP_BUNCHING_WARN` (None below it,
    or when unknown: None / NaN): the one rule the node's diagnostics and the replay use."""
    if fraction is None or not math.isfinite(fraction) or fraction <= STAMP_BUNCHING_WARN:
        return None
    return (f'IMU stamps bunched: {100 * fraction:.0f} % of the steps below '
            f'{SHORT_STEP_PERIODS:g} sample period (stamped on delivery, in packets?); each '
            'step is integrated as stamped: stamp at sampling')


def relative_time_s(stamp_ns: int, epoch_ns: int) -> float:
    """The navigator's time (s) of a stamp: ns since the epoch / 1e9 (float64 keeps ns
    resolution even for epoch-based stamps)."""
    return (stamp_ns - epoch_ns) / 1e9


def plausible_rate_hz(rate_hz: float) -> bool:
    """True for a rate within `RATE_LIMITS_HZ`."""
    lo, hi = RATE_LIMITS_HZ
    return math.isfinite(rate_hz) and lo <= rate_hz <= hi


#: A rate of any axis beyond this factor of a learnt ceiling refutes it (the Koroglu runs'
#: compensated output exceeds its flat tops by up to 2 % on single samples, and its axes' and
#: signs' learnt levels spread over 3 %, 492-507 deg/s: the runs' peak 513 deg/s is 1.04 x
#: their lowest learnt level).
CEILING_REFUTED = 1.05
#: A flat top's duration may fall short of ``imu.gyro_clip_flat_ms`` by this fraction: stamps
#: jitter (+-10 us per step on the Koroglu logs, so 4 steps of 5 ms measure 19.99-20.01 ms).
FLAT_SLACK = 0.01
#: A flat top spans at least this many samples (3 sample steps) besides its duration: at 100 Hz
#: and below, 20 ms is 2 steps or fewer, and a smooth apex with its two neighbours stays within
#: the tolerance once white noise of a few tenths of a percent is added (a simulated walk at
#: ARW 10 deg/sqrt(h), 100 Hz: 422 / 427 / 422 deg/s tops, ceilings learnt at every stride).
FLAT_MIN_SAMPLES = 4
#: Flat tops at one level (within the tolerance) that make it the ceiling: one. A flat top
#: (>= ``imu.gyro_clip_flat_ms`` and `FLAT_MIN_SAMPLES` samples within the tolerance, above
#: ``imu.gyro_clip_min_deg_s``, entered from below, not exceeded in its excursion) is already
#: the signature of saturation; waiting for a second one let a stream's first clipped strides
#: through unflagged, their hidden rotation lost (`bench/clip_startup_oracle.py`). A level a
#: later rate exceeds is refuted (`CEILING_REFUTED`). Measured: the real walks (x-io, OpenShoe,
#: gaitmap, UMN, Koroglu 31-33 / 36) still get no flag, nor do unclipped simulated gaits
#: (`bench/clip_single_top_guard.py`); Koroglu runs mean RMSE 2.18 -> 1.70 m (README).
CEILING_TOPS = 1


class GyroCeiling:
    """The learnt saturation level of one gyro axis, both signs (rad/s; rule in the module
    docstring). `update` takes the axis's rate and the previous accepted sample's |rate|."""

    __slots__ = ("min_rad_s", "tol", "flat_s", "band", "ceiling", "levels", "sign", "window",
                 "before", "done", "candidate")

    def __init__(self, min_rad_s: float, tolerance: float, flat_s: float,
                 band: float | None = None):
        self.min_rad_s, self.tol, self.flat_s = min_rad_s, tolerance, flat_s
        # a sample within this fraction below the learnt ceiling is clipped (None: tolerance)
        self.band = tolerance if band is None else band
        self.ceiling = [None, None]  # per sign (0: positive, 1: negative), |rate| rad/s
        self.levels = ([], [])  # flat-top levels seen once, per sign
        self.sign = None  # the current excursion's sign (None: no excursion)
        self.window = deque()  # (t, |rate|) of the flat stretch ending at the last sample
        self.before = 0.0  # |rate| of the sample before the window
        self.done = False  # the window's flat stretch is counted
        self.candidate = None  # the excursion's last flat level, not exceeded since

    def update(self, v: float, prev_abs: float, t: float) -> bool:
        """True if this sample is clipped (at the learnt ceiling of its sign)."""
        av = abs(v)
        if av < self.min_rad_s:
            if self.sign is not None:
                self._end_excursion()
            return False
        s = 0 if v >= 0.0 else 1
        ceiling = self.ceiling[s]
        if ceiling is not None:
            if av <= ceiling * CEILING_REFUTED:
                return av >= ceiling * (1.0 - self.band)
            self.ceiling[s] = None  # a rate well beyond it: that level was not the ceiling
            self.levels[s].clear()
        if self.sign != s or prev_abs < self.min_rad_s:  # a new excursion above the minimum
            if self.sign is not None:
                self._end_excursion()
            self.sign, self.done, self.before = s, False, prev_abs
            self.window.clear()
        tol = self.tol
        if self.candidate is not None and av > self.candidate * (1.0 + tol):
            self.candidate = None  # the rate rose beyond that flat stretch: not a top
        # The flat stretch ending here: the longest within the tolerance (a flat top that
        # wanders is found on its flattest part, not only from its first sample); each
        # stretch counts once.
        w = self.window
        w.append((t, av))
        lo = min(x for _, x in w)
        hi = max(x for _, x in w)
        while hi - lo > tol * av:
            self.before = w.popleft()[1]
            self.done = False
            lo = min(x for _, x in w)
            hi = max(x for _, x in w)
        if (not self.done and self.before < w[0][1] and len(w) >= FLAT_MIN_SAMPLES
                and t - w[0][0] >= self.flat_s * (1.0 - FLAT_SLACK)):
            self.done = True
            self.candidate = 0.5 * (lo + hi)
        return False

    def _end_excursion(self) -> None:
        """The excursion above the minimum rate ended: its top flat level, if no later rate
        of the excursion exceeded it, is a flat top; two at one level are the ceiling."""
        level, s = self.candidate, self.sign
        self.candidate, self.sign = None, None
        if level is None:
            return
        seen = self.levels[s]
        if sum(abs(level - x) <= self.tol * x for x in seen) + 1 >= CEILING_TOPS:
            self.ceiling[s] = level
        else:
            seen.append(level)
            del seen[:-8]


def reason_of(code: int) -> str | None:
    """The rejection reason of a `check_batch` code (None for 0, accepted)."""
    return None if code == 0 else REJECTION_REASONS[code - 1]


class InputGate:
    """Input rules, per-reason counters, clip counters, time base and rate of one IMU stream.

    ``imu``: the `ImuConfig` (full scales and hard limits, rad/s and m/s^2);
    ``reset_on_time_jump``: take a confirmed backward time jump (else keep rejecting it).
    `restart` forgets the stream (time order, frame id) and keeps the counters and the epoch.
    Counters: ``accepted``, ``rejections`` (per reason), ``clipped`` (per axis),
    ``saturated`` (accepted samples with any axis at full scale), ``time_jumps``,
    ``interleaving_detections``.
    """

    def __init__(self, imu, reset_on_time_jump: bool = True):
        self.rejections = dict.fromkeys(REJECTION_REASONS, 0)
        self.clipped = dict.fromkeys(CLIP_KEYS, 0)
        self.accepted = 0
        self.saturated = 0
        self.time_jumps = 0
        self.interleaving_detections = 0
        self.reset_on_time_jump = bool(reset_on_time_jump)
        self.reference_rate_hz = math.nan
        self.rate_hint_hz = math.nan  # the rate for the threshold before one is learnt
        self.epoch_ns = None
        self.configure(imu)
        self.restart()
        # The sensor's learnt gyro ceilings and the largest |gyro| of any axis so far, rad/s
        # (kept by `restart`: properties of the sensor).
        self.gyro_peak_rad_s = 0.0
        self.ceilings = tuple(GyroCeiling(self.gyro_clip_min_rad_s, self.gyro_clip_tolerance,
                                          self.gyro_clip_flat_s, self.gyro_clip_band)
                              for _ in range(3))

    def configure(self, imu) -> None:
        """Take the limits of an `ImuConfig` (at construction and at a reset)."""
        self.gyro_range_rad_s = float(imu.gyro_range_rad_s)
        self.accel_range_m_s2 = float(imu.accel_range_m_s2)
        self.gyro_hard_limit_rad_s = float(imu.gyro_hard_limit_rad_s)
        self.accel_hard_limit_m_s2 = float(imu.accel_hard_limit_m_s2)
        self.gyro_clip_min_rad_s = float(imu.gyro_clip_min_rad_s)
        self.gyro_clip_tolerance = float(imu.gyro_clip_tolerance)
        self.gyro_clip_flat_s = float(imu.gyro_clip_flat_s)
        self.gyro_clip_band = float(imu.gyro_clip_band)
        self.gyro_clip_shared_band = float(imu.gyro_clip_shared_band)

    def restart(self) -> None:
        """Forget the stream: the next valid sample is accepted whatever its time or frame."""
        self.frame_id = None
        self.t_first_s = None
        self.t_last_s = None
        self.last_clip_gyro = None
        self._prev_abs_gyro = (0.0, 0.0, 0.0)  # |gyro| of the last accepted sample
        self._recent = deque(maxlen=RATE_WINDOW_SAMPLES)
        self.jump = None  # 'back' / 'forward' after the sample that confirmed a jump, else None
        self.jump_rows = []  # (row, direction) of the confirmed jumps of the last check_batch
        # `check`: the held samples accepted before this one at a forward jump, in time order:
        # (t_s, stamp_ns or None, gyro, accel, clip flags); to be navigated before it
        self.replayed = []
        # [last time, count, refused, samples counted as outliers, their rows in this
        # check_batch call, the samples `check` held: (t, stamp_ns, gyro, accel)] of an
        # out-of-timeline run
        self._candidate = None
        self._threshold = (-1, JUMP_MIN_S)  # (accepted count it was computed at, threshold s)
        self._line_start = self.accepted  # accepted count when the current time line began
        self._header_ns = None  # the stamp of the sample `check_header` passed last
        self._batch_stamps = None  # the stamps of the last `check_headers` call
        self.rebased = False  # `check`: the sample moved the epoch (its time is now 0)
        self.rebase_rows = []  # `check_batch`: rows that moved the epoch
        self.rebased_t = None  # `check_batch`: the times in the new base (None: unchanged)
        self.interleaving = None
        self._block_mark = None  # (accepted, received, back steps, time) at the block start

    # -- counters -----------------------------------------------------------------------------
    def discard(self, reason: str, n: int = 1) -> None:
        """Count ``n`` samples a caller rejects itself (e.g. ``rate_unknown``)."""
        self.rejections[reason] += int(n)

    def discard_accepted(self, reason: str, n: int, keep_clock: bool = False) -> None:
        """Turn ``n`` accepted samples into rejections for ``reason`` (a caller held them and
        then found them unusable); the time order restarts, unless ``keep_clock`` (the last
        accepted sample stays the time line's, e.g. held samples from before a jump)."""
        self.accepted -= int(n)
        self.rejections[reason] += int(n)
        if keep_clock:
            self._line_start -= int(n)
            return
        self._line_start = self.accepted
        self.t_first_s = self.t_last_s = None
        self._recent.clear()
        self._candidate = None
        self._block_mark = None

    @property
    def rejected(self) -> int:
        return sum(self.rejections.values())

    @property
    def received(self) -> int:
        """Samples offered to the gate: accepted + rejected."""
        return self.accepted + self.rejected

    def jump_threshold_s(self) -> float:
        """max(`JUMP_MIN_S`, `JUMP_PERIODS` periods at `rate_hz`) (s): a step beyond it, either
        way, is out of the stream's time line (`rate_hint_hz` until a rate is learnt, if set: a
        file reader's estimate from all its stamps). Cached until the next accepted sample."""
        at, thr = self._threshold
        if at != self.accepted:
            rate = self.rate_hz
            if not rate > 0:
                rate = self.rate_hint_hz
            thr = max(JUMP_MIN_S, JUMP_PERIODS / rate) if rate > 0 else JUMP_MIN_S
            self._threshold = (self.accepted, thr)
        return thr

    def _off_timeline(self, t, row=None, sample=None) -> str:
        """Verdict on a finite time more than `JUMP_MIN_S` from the last accepted one:
        'late' (time_not_increasing), 'in' (accept), 'outlier', or 'confirm' (a jump
        confirmed by this sample, `JUMP_CONFIRM_SAMPLES` in a run; `jump` is set once the
        sample is accepted). ``row``: its row in a `check_batch` call; ``sample``: its
        (gyro, accel), held by `check` while the run could still confirm a jump."""
        thr = self.jump_threshold_s()
        d = t - self.t_last_s
        if 0.0 < d <= thr:
            return "in"
        if -thr <= d <= 0.0:
            return "late"
        c = self._candidate
        if c is not None and 0.0 < t - c[0] <= 0.1 * thr:
            c[0] = t
            c[1] += 1
        else:
            c = self._candidate = [t, 1, False, 0, [], []]
        if c[1] >= JUMP_CONFIRM_SAMPLES and not c[2]:
            if (d < 0.0 and not self.reset_on_time_jump
                    and self.accepted - self._line_start >= JUMP_CONFIRM_SAMPLES):
                c[2] = True  # counted once, then kept rejected
                self.time_jumps += 1
                return "outlier"
            return "confirm"
        c[3] += 1
        if row is not None:
            c[4].append(row)
        elif sample is not None and c[1] < JUMP_CONFIRM_SAMPLES:
            c[5].append((t, self._header_ns, *sample))
        return "outlier"

    def _take_jump(self, t, first_ns=None, held=()) -> bool:
        """The sample at ``t`` confirmed a jump and is accepted: a new time line starts with the
        samples held before it (``held``: those of earlier `check` / `check_batch` calls, the
        run's `_candidate` [5]), accepted now in time order (`_replay`; a `check_batch` call
        accepts its own rows, `_held_rows`). True if the epoch moved to ``first_ns``, the stamp
        of the new line's first sample (None: not known, no move): the line left held fewer
        than `JUMP_CONFIRM_SAMPLES` accepted samples."""
        self.jump = "back" if t < self.t_last_s else "forward"
        self.time_jumps += 1
        short = self.accepted - self._line_start < JUMP_CONFIRM_SAMPLES
        rebase = (short and first_ns is not None and self.epoch_ns is not None
                  and all(h[1] is not None for h in held))
        if rebase:
            self.epoch_ns = int(first_ns)
            self.t_first_s = None
        self._line_start = self.accepted
        self._recent.clear()
        self._block_mark = None
        c = self._candidate
        if held:
            self._replay(held, rebase)
        if c is not None:  # the run's outliers that were not held (none in practice)
            earlier = c[3] - len(c[4])
            self.rejections["time_outlier"] -= earlier
            self.rejections["time_jump_start"] += earlier
        self._candidate = None
        return rebase

    def _back_count(self) -> int:
        r = self.rejections
        return r["time_not_increasing"] + r["time_outlier"] + r["time_jump_start"]

    def _end_block(self, accepted: int, back: int, t: float) -> None:
        """At every `INTERLEAVE_BLOCK` accepted samples (``accepted``, ``back`` out-of-order
        rejections so far, ``t`` the time of the last accepted one): judge interleaving."""
        mark = self._block_mark
        self._block_mark = (accepted, back, t)
        if mark is None:
            return
        n_acc, n_back, span = accepted - mark[0], back - mark[1], t - mark[2]
        timed = n_acc + n_back
        reason = None
        if timed and n_back > INTERLEAVE_BACK_FRACTION * timed:
            reason = (f"{n_back} of {timed} stamps out of order in the last block: messages "
                      "from several publishers interleave on the IMU topic")
        ref = self.reference_rate_hz
        if reason is None and span > 0 and ref > 0 and n_acc / span > INTERLEAVE_RATE_RATIO * ref:
            reason = (f"accepted rate {n_acc / span:.0f} Hz against {ref:.0f} Hz navigated: "
                      "messages from several publishers interleave on the IMU topic (or "
                      "input.nominal_rate_hz is wrong)")
        if reason is not None and self.interleaving is None:
            self.interleaving_detections += 1
        self.interleaving = reason

    @property
    def rate_hz(self) -> float:
        """`estimate_rate_hz` over the last `RATE_WINDOW_SAMPLES` accepted times (NaN before
        two)."""
        return estimate_rate_hz(self._recent) if len(self._recent) > 1 else math.nan

    @property
    def short_step_fraction(self) -> float:
        """`short_step_fraction` of the last `RATE_WINDOW_SAMPLES` accepted times (NaN before
        two)."""
        return short_step_fraction(self._recent) if len(self._recent) > 1 else math.nan

    # -- header rules (ROS stamps and frame ids) ----------------------------------------------
    def check_header(self, sec: int, nanosec: int, frame_id: str) -> str | None:
        """The header rules for one message; None if it passes (the first valid one sets the
        epoch and the stream's frame id), else the reason, counted."""
        if sec < 0 or nanosec >= _NS_PER_S or nanosec < 0 or (sec == 0 and nanosec == 0):
            self.rejections["invalid_stamp"] += 1
            return "invalid_stamp"
        if self.frame_id is None:
            self.frame_id = frame_id
        elif frame_id != self.frame_id:
            self.rejections["frame_id_changed"] += 1
            return "frame_id_changed"
        if self.epoch_ns is None:
            self.epoch_ns = sec * _NS_PER_S + nanosec
        self._header_ns = sec * _NS_PER_S + nanosec
        return None

    def time_s(self, stamp_ns: int) -> float:
        """Seconds since the epoch of a stamp (ns) that passed `check_header`."""
        return relative_time_s(stamp_ns, self.epoch_ns)

    def check_headers(self, stamps_ns, frame_ids):
        """`check_header` for arrays: (codes (N,) int8, 0 = passed, else 1 + the index in
        `REJECTION_REASONS`; t_s (N,) seconds since the epoch, NaN where rejected)."""
        stamps = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
        n = stamps.shape[0]
        codes = np.zeros(n, dtype=np.int8)
        valid = stamps > 0
        codes[~valid] = _CODE["invalid_stamp"]
        idx = np.flatnonzero(valid)
        if idx.size and self.frame_id is None:
            self.frame_id = frame_ids[idx[0]]
        if idx.size:
            frames = np.asarray(frame_ids, dtype=object).reshape(-1)
            other = np.flatnonzero(valid & (frames != self.frame_id))
            codes[other] = _CODE["frame_id_changed"]
        passed = np.flatnonzero(codes == 0)
        self._batch_stamps = stamps
        if passed.size and self.epoch_ns is None:
            self.epoch_ns = int(stamps[passed[0]])
        for name in ("invalid_stamp", "frame_id_changed"):
            self.rejections[name] += int((codes == _CODE[name]).sum())
        t = np.full(n, np.nan)
        if passed.size:
            t[passed] = (stamps[passed] - np.int64(self.epoch_ns)) / 1e9
        return codes, t

    # -- sample rules (everyone) --------------------------------------------------------------
    def check(self, t, gyro, accel) -> str | None:
        """The sample rules for one sample (s, rad/s, m/s^2; sequences of 3 floats). None if
        accepted (the clock advances; `last_clip_gyro` holds the per-axis clip flags, or None;
        `jump` says whether it confirmed a time jump), else the reason, counted."""
        isfinite = math.isfinite
        g0, g1, g2 = gyro
        a0, a1, a2 = accel
        self.jump = None
        self.rebased = False
        if self.replayed:
            self.replayed = []
        confirm = False
        last = self.t_last_s
        if not (isfinite(t) and isfinite(g0) and isfinite(g1) and isfinite(g2)
                and isfinite(a0) and isfinite(a1) and isfinite(a2)):
            reason = "non_finite"
        elif last is not None and not -JUMP_MIN_S < t - last <= JUMP_MIN_S and (
                verdict := self._off_timeline(t, sample=(gyro, accel))) != "in":
            reason = "time_not_increasing" if verdict == "late" else "time_outlier"
            confirm = verdict == "confirm"
            if confirm:
                reason = self._admit(t, g0, g1, g2, a0, a1, a2, confirm)
        elif last is not None and t <= last:
            reason = "time_not_increasing"
        else:
            reason = self._admit(t, g0, g1, g2, a0, a1, a2, False)
        if reason is None:
            return None
        self.rejections[reason] += 1
        return reason

    def _held(self) -> list:
        """At a confirmed jump: the samples of its run held before the confirming one
        (`check`, or earlier `check_batch` calls), (t, stamp_ns or None, gyro, accel)."""
        c = self._candidate
        return [] if c is None else c[5]

    def _replay(self, held, rebase: bool) -> None:
        """Accept the ``held`` samples of a confirmed jump (`_held`), in time order, with the
        value rules (their times from their stamps if the epoch moved, ``rebase``): their
        ``time_outlier`` rejections become acceptances (or ``beyond_hard_limit``); `replayed`
        lists the accepted ones for the navigator."""
        c = self._candidate
        self.rejections["time_outlier"] -= len(held)
        c[3] -= len(held)
        replayed = []
        for th, stamp_ns, gh, ah in held:
            if rebase:
                th = relative_time_s(stamp_ns, self.epoch_ns)
            if self._admit(th, *gh, *ah, False) is None:
                replayed.append((th, stamp_ns, gh, ah, self.last_clip_gyro))
            else:
                self.rejections["beyond_hard_limit"] += 1
        self._candidate = c  # `_admit` ended the run; the confirming sample closes it
        self.replayed = replayed  # on the new time line (`_take_jump`)

    def _admit(self, t, g0, g1, g2, a0, a1, a2, jump) -> str | None:
        """The value rules of a sample in the time line (or confirming a jump: the samples
        held before it are accepted first, `_take_jump`): None and the clock advances, or
        ``beyond_hard_limit`` (not counted here)."""
        gyro = (g0, g1, g2)
        g0, g1, g2, a0, a1, a2 = abs(g0), abs(g1), abs(g2), abs(a0), abs(a1), abs(a2)
        gh, ah = self.gyro_hard_limit_rad_s, self.accel_hard_limit_m_s2
        if g0 > gh or g1 > gh or g2 > gh or a0 > ah or a1 > ah or a2 > ah:
            return "beyond_hard_limit"
        if jump:
            stamp_ns, self._header_ns = self._header_ns, None
            held = self._held()
            first_ns = None if stamp_ns is None else (held[0][1] if held else stamp_ns)
            if self._take_jump(t, first_ns, held):
                self.rebased, t = True, relative_time_s(stamp_ns, self.epoch_ns)
        gr, ar = self.gyro_range_rad_s, self.accel_range_m_s2
        clip = None
        cmin = self.gyro_clip_min_rad_s
        low = min(cmin, gr)
        if g0 >= low or g1 >= low or g2 >= low or self._prev_abs_gyro != _ZERO3:
            clip = self._gyro_clip(gyro, t)
            self._prev_abs_gyro = (g0, g1, g2) if max(g0, g1, g2) >= cmin else _ZERO3
        if clip is not None:
            self._count_clip(clip, 0)
        if a0 >= ar or a1 >= ar or a2 >= ar:
            self._count_clip((a0 >= ar, a1 >= ar, a2 >= ar), 3)
            self.saturated += 1
        elif clip is not None:
            self.saturated += 1
        self.last_clip_gyro = clip
        if self.t_first_s is None:
            self.t_first_s = t
        self.t_last_s = t
        self._candidate = None
        self.accepted += 1
        self._recent.append(t)
        if self._block_mark is None or self.accepted - self._block_mark[0] >= INTERLEAVE_BLOCK:
            self._end_block(self.accepted, self._back_count(), t)
        return None

    def _gyro_clip(self, gyro, t) -> tuple | None:
        """Per-axis clip flags of an accepted sample (range, learnt ceiling of the axis, or
        the shared full scale, `shared_clip_level_rad_s`, on a flat step), or None."""
        gr, prev, ceil = self.gyro_range_rad_s, self._prev_abs_gyro, self.ceilings
        a0, a1, a2 = abs(gyro[0]), abs(gyro[1]), abs(gyro[2])
        self._refute_ceilings(max(a0, a1, a2))  # before this sample can be flagged by one
        own = (ceil[0].update(gyro[0], prev[0], t), ceil[1].update(gyro[1], prev[1], t),
               ceil[2].update(gyro[2], prev[2], t))
        self._refute_ceilings(0.0)  # a level learnt just now (an excursion's end) below the peak
        shared = self.shared_clip_level_rad_s()
        if shared != math.inf:  # where an axis and sign has its own ceiling, that one rules
            # At the shared level, a clipped sample is flat: within the tolerance of the
            # sample before it (a smooth peak passing the level is not).
            own = tuple(own[i] or (abs(gyro[i]) >= shared
                                   and abs(abs(gyro[i]) - prev[i]) <= ceil[i].tol * abs(gyro[i])
                                   and ceil[i].ceiling[0 if gyro[i] >= 0.0 else 1] is None)
                        for i in range(3))
        flags = (a0 >= gr or own[0], a1 >= gr or own[1], a2 >= gr or own[2])
        return flags if (flags[0] or flags[1] or flags[2]) else None

    def _ceiling_flags(self, gyro, t, prev) -> np.ndarray:
        """`_gyro_clip` of M accepted samples in order (gyro (M, 3) rad/s, t (M,) s, prev
        (M, 3) the |gyro| of the accepted sample before each, zeros below the minimum rate):
        clip flags (M, 3) bool. In the compiled kernel where built (`kernel.ceiling_flags`,
        the same flags and ceilings), else `_ceiling_flags_python`."""
        if kernel.CEILING_BACKEND == "c" and t.shape[0] >= _KERNEL_MIN_ROWS:
            return kernel.ceiling_flags(self, gyro, t, prev, CEILING_REFUTED, FLAT_SLACK)
        return self._ceiling_flags_python(gyro, t, prev)

    def _ceiling_flags_python(self, gyro, t, prev) -> np.ndarray:
        """`_ceiling_flags` one sample at a time (the reference)."""
        out = np.zeros((t.shape[0], 3), dtype=bool)
        for k, (gk, tk, pk) in enumerate(zip(gyro.tolist(), t.tolist(), prev.tolist(),
                                             strict=True)):
            self._prev_abs_gyro = tuple(pk)
            flags = self._gyro_clip(gk, tk)
            if flags is not None:
                out[k] = flags
        return out

    def _refute_ceilings(self, rate_abs: float) -> None:
        """One full scale: the largest |rate| of any axis and sign so far
        (``gyro_peak_rad_s``, with ``rate_abs``, the largest |axis| of this sample) beyond
        `CEILING_REFUTED` x a learnt ceiling of any axis and sign refutes that ceiling (a
        level learnt below it is refuted before it flags a sample)."""
        peak = self.gyro_peak_rad_s
        if rate_abs > peak:
            peak = self.gyro_peak_rad_s = rate_abs
        for g in self.ceilings:
            for s, level in enumerate(g.ceiling):
                if level is not None and peak > CEILING_REFUTED * level:
                    g.ceiling[s] = None
                    g.levels[s].clear()

    def shared_clip_level_rad_s(self) -> float:
        """The level (rad/s) at or above which a sample on any axis and sign is clipped: the
        lowest learnt ceiling x (1 - ``imu.gyro_clip_shared_band``), one full scale for the
        device's three axes; inf before a ceiling is learnt or with the band 0."""
        if self.gyro_clip_shared_band <= 0.0:
            return math.inf
        lowest = math.inf
        for g in self.ceilings:
            for level in g.ceiling:
                if level is not None and level < lowest:
                    lowest = level
        return lowest * (1.0 - self.gyro_clip_shared_band)

    def _count_clip(self, flags, offset) -> None:
        for i in range(3):
            if flags[i]:
                self.clipped[CLIP_KEYS[offset + i]] += 1

    def check_batch(self, t, gyro, accel, codes=None):
        """`check` for arrays (N,), (N,3), (N,3): the same rules, vectorised except the time
        order. ``codes``: rows already rejected (and counted) by `check_headers`, kept as they
        are. Returns (ok (N,) bool, codes (N,) int8, clipped gyro axes (N,3) bool). After a
        rebase (`rebase_rows`), `rebased_t` holds ``t`` with the rows from it on in the new
        base (the stamps of the `check_headers` call just before)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        n = t.shape[0]
        stamps, self._batch_stamps = self._batch_stamps, None
        if stamps is not None and stamps.shape[0] != n:
            stamps = None
        self.rebase_rows = []
        self.rebased_t = None
        codes = np.zeros(n, dtype=np.int8) if codes is None else np.array(codes, np.int8)
        pre = codes != 0
        finite = np.isfinite(t) & _all3(np.isfinite(gyro)) & _all3(np.isfinite(accel))
        with np.errstate(invalid="ignore"):
            abs_g, abs_a = np.abs(gyro), np.abs(accel)
            beyond = (_any3(abs_g > self.gyro_hard_limit_rad_s)
                      | _any3(abs_a > self.accel_hard_limit_m_s2))
            clip_g = abs_g >= self.gyro_range_rad_s
            clip_a = abs_a >= self.accel_range_m_s2
        codes[~pre & ~finite] = _CODE["non_finite"]
        candidates = np.flatnonzero(~pre & finite)
        back_before = self._back_count()
        accepted_before = self.accepted
        self.jump = None
        self.jump_rows = []
        self.replayed = []
        if self._candidate is not None:
            self._candidate[4] = []  # rows of earlier calls are counted already
        last = self.t_last_s
        late, outlier = _CODE["time_not_increasing"], _CODE["time_outlier"]
        beyond_code = _CODE["beyond_hard_limit"]
        flushed = 0  # rows before it are in the counters and the rate window
        start = 0  # the first row of the current time line in this batch
        last_at_slow = last
        lo, hi = -JUMP_MIN_S, JUMP_MIN_S
        t_cand = t[candidates]
        steps = np.diff(t_cand) if last is None else np.diff(t_cand, prepend=last)
        # The common case at once: each candidate within (0, JUMP_MIN_S] after the one before
        # and within the hard limits, where the loop below only moves `last` along.
        in_line = (candidates.size > 0 and not beyond[candidates].any()
                   and bool(((steps > 0.0) & (steps <= hi)).all()))
        if in_line:
            last = float(t_cand[-1])
        pending = candidates[:0] if in_line else candidates
        times = t[pending].tolist()
        for j, (k, bk) in enumerate(zip(pending.tolist(), beyond[pending].tolist(),
                                        strict=True)):
            tk = times[j]
            if last is not None:
                d = tk - last
                if lo < d <= hi:
                    if d <= 0.0:
                        codes[k] = late
                        continue
                else:  # rare: far from the time line (the threshold needs the rate so far)
                    self._flush_accepted(t, np.flatnonzero(codes[flushed:k] == 0) + flushed)
                    flushed = k
                    if last != last_at_slow:
                        self._candidate = None  # a sample was accepted since: a new run
                    self.t_last_s = last
                    verdict = self._off_timeline(tk, k)
                    last_at_slow = last
                    if verdict == "late":
                        codes[k] = late
                        continue
                    if verdict == "outlier" or (verdict == "confirm" and bk):
                        codes[k] = outlier if verdict == "outlier" else beyond_code
                        continue
                    if verdict == "confirm":
                        # The new line: the samples held in earlier calls (`replayed`), this
                        # call's rows of the run (`_held_rows`), then this row.
                        earlier = self._held()
                        held = self._held_rows(codes, beyond, beyond_code)
                        start = int(held[0]) if held.size else k
                        first_ns = (None if stamps is None else earlier[0][1] if earlier
                                    else int(stamps[start]))
                        if self._take_jump(tk, first_ns, earlier):
                            t = t.copy() if self.rebased_t is None else t
                            t[start:] = np.where(np.isnan(t[start:]), np.nan, (
                                stamps[start:] - np.int64(self.epoch_ns)) / 1e9)
                            self.rebased_t = t
                            self.rebase_rows.append(start)
                            times[j:] = t[pending[j:]].tolist()
                            tk = times[j]
                        if held.size:  # accepted before the confirming row
                            self._flush_accepted(t, held)
                        self.jump_rows.append((start, self.jump))
            if bk:
                codes[k] = beyond_code
                continue
            last = tk
        self._flush_accepted(t, np.flatnonzero(codes[flushed:] == 0) + flushed)
        if last != last_at_slow:
            self._candidate = None
        c = self._candidate
        if c is not None and c[4]:  # an open run: its samples, for a later call's jump
            room = JUMP_CONFIRM_SAMPLES - 1 - len(c[5])
            c[5].extend((t[r], None if stamps is None else int(stamps[r]), tuple(gyro[r]),
                         tuple(accel[r])) for r in c[4][:max(room, 0)])
        self.t_last_s = last
        self.jump = self.jump_rows[-1][1] if self.jump_rows else None
        ok = codes == 0
        idx = np.flatnonzero(ok)
        for name in ("non_finite", "time_not_increasing", "time_outlier", "time_jump_start",
                     "beyond_hard_limit"):
            self.rejections[name] += int((codes[~pre] == _CODE[name]).sum())
        if idx.size:
            # The learnt ceilings: sequential over the accepted samples at a high rate (and
            # the one after each, which ends a flat-top run), as `check` does one by one.
            high = _any3(abs_g[idx] >= self.gyro_clip_min_rad_s)
            prev_high = np.concatenate(([self._prev_abs_gyro != _ZERO3], high[:-1]))
            rows = np.flatnonzero(high | prev_high)
            if rows.size:
                # |gyro| of the accepted sample before each row (zeros below the minimum)
                ag = abs_g[idx]
                prev = np.zeros((rows.size, 3))
                after = prev_high[rows] & (rows > 0)
                prev[after] = ag[rows[after] - 1]
                if rows[0] == 0:
                    prev[0] = self._prev_abs_gyro
                sel = idx[rows]
                clip_g[sel] = self._ceiling_flags(gyro[sel], t[sel], prev)
                self._prev_abs_gyro = tuple(ag[-1].tolist()) if high[-1] else _ZERO3
            clip_g = clip_g & ok[:, None]
            clip_a = clip_a & ok[:, None]
            sums = np.concatenate([clip_g.sum(axis=0), clip_a.sum(axis=0)])
            for key, count in zip(CLIP_KEYS, sums.tolist(), strict=True):
                self.clipped[key] += int(count)
            self.saturated += int((_any3(clip_g) | _any3(clip_a)).sum())
            self.last_clip_gyro = _clip_tuple(clip_g[idx[-1]])
            r = len(self.replayed)  # accepted before the rows of the new line, as `check`
            self._blocks_of_batch(t, codes, ok, start, accepted_before + r, back_before - r)
        else:
            clip_g = np.zeros((n, 3), dtype=bool)
        return ok, codes, clip_g

    def _held_rows(self, codes, beyond, beyond_code) -> np.ndarray:
        """`check_batch` at a confirmed jump: the rows of this call held before the confirming
        one (the run's, `_candidate` [4]) get their codes now (0, or ``beyond_hard_limit``);
        returns the accepted ones. (Those held in an earlier call were returned rejected:
        accepted now, they are in `replayed`, for the navigator.)"""
        c = self._candidate
        if c is None or not c[4]:
            return np.zeros(0, dtype=np.int64)
        rows = np.array(c[4], dtype=np.int64)
        codes[rows] = np.where(beyond[rows], beyond_code, 0)
        c[3] -= rows.size
        c[4] = []
        return rows[codes[rows] == 0]

    def _flush_accepted(self, t, rows) -> None:
        """Count the accepted ``rows`` of a `check_batch` call and add their times to the
        rate window."""
        if rows.size:
            if self.t_first_s is None:
                self.t_first_s = float(t[rows[0]])
            self.accepted += int(rows.size)
            self._recent.extend(t[rows[-RATE_WINDOW_SAMPLES:]].tolist())

    def _blocks_of_batch(self, t, codes, ok, start, accepted_before, back_before) -> None:
        """The interleaving blocks (`_end_block`) ending within a `check_batch` call, from the
        first row of its last time line on (every `INTERLEAVE_BLOCK`-th accepted row)."""
        rows = np.flatnonzero(ok[start:]) + start
        if not rows.size:
            return
        acc_cum = accepted_before + np.cumsum(ok)
        back = ((codes == _CODE["time_not_increasing"]) | (codes == _CODE["time_outlier"])
                | (codes == _CODE["time_jump_start"]))
        back_cum = back_before + np.cumsum(back)
        mark = self._block_mark
        first = 0 if mark is None else max(0, mark[0] + INTERLEAVE_BLOCK - int(acc_cum[rows[0]]))
        for j in range(first, rows.size, INTERLEAVE_BLOCK):
            k = int(rows[j])
            self._end_block(int(acc_cum[k]), int(back_cum[k]), float(t[k]))


def _any3(flags) -> np.ndarray:
    """``flags.any(axis=1)`` of an (N, 3) bool array (an or of its columns: several times
    faster than numpy's reduction along a short axis)."""
    return flags[:, 0] | flags[:, 1] | flags[:, 2]


def _all3(flags) -> np.ndarray:
    """``flags.all(axis=1)`` of an (N, 3) bool array, as `_any3`."""
    return flags[:, 0] & flags[:, 1] & flags[:, 2]


def _clip_tuple(row) -> tuple | None:
    return tuple(bool(c) for c in row) if row.any() else None
