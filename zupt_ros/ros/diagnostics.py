"""The node's diagnostics as pure functions of a snapshot (numpy only, no rclpy).

`ZuptNode` gathers a `DiagnosticSnapshot` (its counters, the navigator's last state, the gait,
the input gate's counters and rate, the latency statistics); `diagnostic_values` turns it into
the numeric key-values and `assess` into a level and a message, against the counters of the
previous publication (`DiagnosticMark`). Nothing here changes state: the node moves the mark
and resets the latency window explicitly after publishing.

Levels are those of diagnostic_msgs/DiagnosticStatus (`OK`, `WARN`, `ERROR`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from zupt_ros.core.analytic import HIGH_ARW_FLAG_RATIO, VRW_FLAG_RATIO, cep50_m
from zupt_ros.core.input_gate import bunched_stamps_warning
from zupt_ros.ros import frames

OK, WARN, ERROR = 0, 1, 2
#: Thresholds.
RATIO_WARN = 3.0  # filter sigma / analytic sigma
RATE_LOW_FRACTION = 0.9  # measured / input.nominal_rate_hz
NO_STANCE_WARN_S = 10.0  # IMU-stamp time without a stance while aligned
INPUT_STALE_S = 0.5  # wall time without any IMU message (after the first); node.stale_timeout_s
#: Rate health, like diagnostic_updater's FrequencyStatus (tolerance 0.1): the accepted samples
#: of a window per second of their stamps, against the expected rate (input.nominal_rate_hz,
#: else the rate learned from the first stamps). Stamp time, not wall time: a replay faster
#: than real time or a burst is not a rate fault; lost or extra messages are.
RATE_TOLERANCE = 0.1
RATE_MIN_SAMPLES = 20  # fewer accepted samples in a window: no rate verdict

_GAIT_KEYS = ('stride_period_s', 'stance_s', 'stance_fraction', 'stride_length_m',
              'mean_speed_mps')


@dataclass(frozen=True)
class DiagnosticSnapshot:
    """What the diagnostics are computed from (read at one instant)."""

    state: object  # the navigator's last NavState, or None
    gait: dict  # _GAIT_KEYS (NaN when unknown) and 'strides'
    input_rate_hz: float
    nominal_rate_hz: float
    navigator_rate_hz: float
    imu_publishers: int
    messages_received: int
    samples_accepted: int
    poses_published: int
    rejections: dict
    clipped: dict
    gaps: int
    realignments: int
    internal_errors: int
    latency: dict  # `LatencyStats.snapshot`
    wall_s: float  # time.monotonic() at the snapshot
    last_arrival_s: float | None  # time.monotonic() of the last IMU message
    rate_known: bool
    last_stance_t_s: float | None  # navigator time of the last stance while aligned
    imu_topic: str = ''
    time_jumps: int = 0  # confirmed jumps of the IMU stamps (`InputGate`)
    time_jump_resets: int = 0  # re-initialisations at backward jumps
    interleaving: str = ''  # the gate's reason while publishers interleave, else ''
    interleaving_detections: int = 0
    #: `Navigator.analytic_validity` (the bound's VRW / high-ARW checks), None: gait unknown
    analytic_validity: dict | None = None
    stale_timeout_s: float = INPUT_STALE_S
    last_stamp_ns: int | None = None  # stamp of the last accepted sample
    degraded: bool = False  # `Navigator.degraded`: a gap's unknown motion, until a stance
    #: `InputGate.short_step_fraction`: recent steps below half a period (stamps bunched)
    short_step_fraction: float = math.nan


@dataclass(frozen=True)
class DiagnosticMark:
    """Counters at the previous diagnostics publication."""

    wall_s: float
    messages_received: int = 0
    internal_errors: int = 0
    rejected_total: int = 0
    gaps: int = 0
    time_jumps: int = 0
    samples_accepted: int = 0
    last_stamp_ns: int | None = None


@dataclass(frozen=True)
class Assessment:
    level: int
    message: str
    receive_rate_hz: float
    stamp_rate_hz: float = math.nan  # accepted samples per second of stamps, this window
    expected_rate_hz: float = math.nan
    errors: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    notes: list = field(default_factory=list)  # said in the message, do not raise the level


def diagnostic_values(snap: DiagnosticSnapshot) -> dict:
    """The numeric diagnostics (NaN where unknown)."""
    nan = math.nan
    st = snap.state
    aligned = bool(st is not None and st.aligned)
    par = perp = a_par = a_perp = cep = a_cep = nan
    if aligned:
        par, perp = st.sigma_par_m, st.sigma_perp_m
        a_par, a_perp = st.sigma_par_analytic_m, st.sigma_perp_analytic_m
        eig = np.linalg.eigvalsh(st.position_covariance[0:2, 0:2])
        if np.all(np.isfinite(eig)):
            cep = cep50_m(*np.sqrt(np.maximum(eig, 0.0)))
        if math.isfinite(a_par) and math.isfinite(a_perp):
            a_cep = cep50_m(a_par, a_perp)
    ratios = [f / a for f, a in ((par, a_par), (perp, a_perp))
              if math.isfinite(f) and math.isfinite(a) and a > 0]
    gait = snap.gait
    values = {
        'aligned': aligned,
        'stance': bool(st is not None and st.stance),
        'sigma_parallel_m': par,
        'sigma_perpendicular_m': perp,
        'sigma_parallel_analytic_m': a_par,
        'sigma_perpendicular_analytic_m': a_perp,
        'cep50_m': cep,
        'cep50_analytic_m': a_cep,
        'filter_to_analytic_ratio': max(ratios) if ratios else nan,
        **_validity_values(snap.analytic_validity),
        **{k: gait.get(k, nan) for k in _GAIT_KEYS},
        'strides': gait.get('strides', 0),
        'input_rate_hz': snap.input_rate_hz,
        'nominal_rate_hz': snap.nominal_rate_hz,
        'navigator_rate_hz': snap.navigator_rate_hz,
        'imu_publishers': snap.imu_publishers,
        'messages_received': snap.messages_received,
        'samples_accepted': snap.samples_accepted,
        'poses_published': snap.poses_published,
        'rejected_total': sum(snap.rejections.values()),
        **{f'rejected_{k}': v for k, v in snap.rejections.items()},
        **snap.clipped,
        'gaps': snap.gaps,
        'degraded': bool(snap.degraded),
        'realignments': snap.realignments,
        'time_jumps': snap.time_jumps,
        'time_jump_resets': snap.time_jump_resets,
        'interleaving_detections': snap.interleaving_detections,
        'short_step_fraction': snap.short_step_fraction,
        'internal_errors': snap.internal_errors,
        **snap.latency,
    }
    if st is not None:
        values['position_east_m'], values['position_north_m'], values['position_up_m'] = (
            float(c) for c in frames.ned_to_enu_vector(st.position_m))
    return values


def assess(snap: DiagnosticSnapshot, values: dict, mark: DiagnosticMark) -> Assessment:
    """Level and reasons from the values, with the changes since ``mark``."""
    errors, warnings = [], []
    new_errors = snap.internal_errors - mark.internal_errors
    new_rejected = values['rejected_total'] - mark.rejected_total
    new_gaps = values['gaps'] - mark.gaps
    received = snap.messages_received - mark.messages_received
    receive_rate = received / max(snap.wall_s - mark.wall_s, 1e-9)
    if new_errors:
        errors.append(f'{new_errors} internal error(s) on IMU messages')
    if snap.interleaving:
        errors.append(snap.interleaving)
    new_jumps = snap.time_jumps - mark.time_jumps
    if new_jumps:
        warnings.append(f'{new_jumps} time jump(s) in IMU stamps'
                        + (' (navigation re-initialised)' if snap.time_jump_resets else ''))
    if snap.last_arrival_s is None:
        warnings.append(f'no IMU messages received yet on {snap.imu_topic} '
                        f"({values['imu_publishers']} publisher(s))")
    elif snap.wall_s - snap.last_arrival_s > snap.stale_timeout_s:
        errors.append(f'input stale: no IMU message for {snap.wall_s - snap.last_arrival_s:.2f}'
                      f' s (node.stale_timeout_s = {snap.stale_timeout_s:g} s)')
    st = snap.state
    if st is not None and not np.all(np.isfinite(st.covariance)):
        errors.append('filter covariance is not finite')
    if snap.last_arrival_s is not None and not values['aligned']:
        warnings.append('not aligned: waiting for rest' if snap.rate_known else
                        'not aligned: estimating the sample rate')
    notes = []
    ratio_warning, ratio_note = ratio_check(values['filter_to_analytic_ratio'],
                                            snap.analytic_validity)
    if ratio_warning:
        warnings.append(ratio_warning)
    if ratio_note:
        notes.append(ratio_note)
    nominal = snap.nominal_rate_hz
    rate = values['input_rate_hz']
    if nominal > 0 and math.isfinite(rate) and rate < RATE_LOW_FRACTION * nominal:
        warnings.append(f'input rate below configured ({rate:.1f} Hz < {nominal:g} Hz)')
    if (values['aligned'] and snap.last_stance_t_s is not None
            and st.t_s - snap.last_stance_t_s > NO_STANCE_WARN_S):
        warnings.append(f'no stance for {st.t_s - snap.last_stance_t_s:.0f} s')
    if new_rejected:
        warnings.append(f'{new_rejected} IMU message(s) rejected')
    if new_gaps:
        warnings.append(f'{new_gaps} gap(s) in IMU stamps')
    bunched = bunched_stamps_warning(values['short_step_fraction'])
    if bunched:
        warnings.append(bunched)
    if snap.degraded and values['aligned']:
        warnings.append('degraded: position covariance grown over a gap '
                        '(input.gap_velocity_bound_mps), until the next stance')
    stamp_rate, expected = _stamp_rate_hz(snap, mark), _expected_rate_hz(snap)
    if math.isfinite(stamp_rate) and math.isfinite(expected):
        if stamp_rate < (1.0 - RATE_TOLERANCE) * expected:
            warnings.append(f'input rate {stamp_rate:.1f} Hz below the expected '
                            f'{expected:.1f} Hz (messages lost?)')
        elif stamp_rate > (1.0 + RATE_TOLERANCE) * expected:
            warnings.append(f'input rate {stamp_rate:.1f} Hz above the expected '
                            f'{expected:.1f} Hz')
    level = ERROR if errors else WARN if warnings else OK
    message = '; '.join(errors + warnings) or 'navigating'
    return Assessment(level=level, message='; '.join([message, *notes]),
                      receive_rate_hz=receive_rate, stamp_rate_hz=stamp_rate,
                      expected_rate_hz=expected, errors=errors, warnings=warnings,
                      notes=notes)

def _validity_values(validity) -> dict:
    """Diagnostics keys of the analytic bound's validity checks (NaN / false when unknown)."""
    if validity is None:
        return {'analytic_valid': False, 'analytic_vrw_ratio': math.nan,
                'analytic_high_arw_ratio': math.nan}
    return {'analytic_valid': not (validity['vrw_flag'] or validity['high_arw_flag']),
            'analytic_vrw_ratio': validity['vrw_ratio'],
            'analytic_high_arw_ratio': validity['high_arw_ratio']}


def validity_reasons(validity) -> list:
    """Why the analytic bound's model does not apply (`Navigator.analytic_validity`): one text
    per raised flag, e.g. "VRW not negligible (ratio 0.46 > 0.1)"; [] when it applies or the
    gait is unknown (None)."""
    reasons = []
    if validity is not None:
        if validity['vrw_flag']:
            reasons.append(f"VRW not negligible (ratio {validity['vrw_ratio']:.2g} > "
                           f"{VRW_FLAG_RATIO:g})")
        if validity['high_arw_flag']:
            reasons.append(f"high ARW (ratio {validity['high_arw_ratio']:.2g} > "
                           f"{HIGH_ARW_FLAG_RATIO:g})")
    return reasons


def validity_report(validity):
    """What ``~/analytic_validity`` carries for a validity dict: (level, message, values) with
    level OK (0) while the bound's model applies and WARN (1) while a flag is raised (the
    message gives the reasons); values: ``analytic_valid``, ``analytic_vrw_ratio``,
    ``analytic_high_arw_ratio``. None while the gait is unknown (no bound is published)."""
    if validity is None:
        return None
    reasons = validity_reasons(validity)
    message = ', '.join(reasons) if reasons else 'the analytic model applies'
    return (WARN if reasons else OK), message, _validity_values(validity)


def ratio_check(ratio: float, validity) -> tuple:
    """(warning or None, note or None) of the filter / analytic ratio check: WARN above
    `RATIO_WARN` while the bound's model applies; while a validity flag is raised (VRW not
    negligible, high ARW: `zupt_ros.core.analytic`) the check is suppressed and the note says
    why."""
    if not math.isfinite(ratio):
        return None, None
    reasons = validity_reasons(validity)
    if reasons:
        return None, ('filter/analytic ratio check suppressed: the analytic model does not '
                      f"apply ({', '.join(reasons)}); ratio {ratio:.1f}")
    if ratio > RATIO_WARN:
        return f'filter sigma exceeds analytic bound by {ratio:.1f}x', None
    return None, None

def _expected_rate_hz(snap: DiagnosticSnapshot) -> float:
    """input.nominal_rate_hz if configured, else the navigator's learned rate (NaN before)."""
    if snap.nominal_rate_hz > 0:
        return float(snap.nominal_rate_hz)
    rate = snap.navigator_rate_hz
    return float(rate) if rate and math.isfinite(rate) else math.nan


def _stamp_rate_hz(snap: DiagnosticSnapshot, mark: DiagnosticMark) -> float:
    """Samples accepted since ``mark`` per second of the stamps they span (NaN with fewer
    than `RATE_MIN_SAMPLES`, or when the stamps went back: a reset or a time jump)."""
    n = snap.samples_accepted - mark.samples_accepted
    if n < RATE_MIN_SAMPLES or snap.last_stamp_ns is None or mark.last_stamp_ns is None:
        return math.nan
    span_ns = snap.last_stamp_ns - mark.last_stamp_ns
    return n * 1e9 / span_ns if span_ns > 0 else math.nan


def mark_of(snap: DiagnosticSnapshot, values: dict) -> DiagnosticMark:
    """The mark to compare the next publication against."""
    return DiagnosticMark(wall_s=snap.wall_s, messages_received=snap.messages_received,
                          internal_errors=snap.internal_errors,
                          rejected_total=values['rejected_total'], gaps=values['gaps'],
                          time_jumps=snap.time_jumps,
                          samples_accepted=snap.samples_accepted,
                          last_stamp_ns=snap.last_stamp_ns)


def format_value(value) -> str:
    """A diagnostics value: integers as such, floats with 9 significant digits, 'nan' if
    unknown."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, int):
        return str(value)
    value = float(value)
    return 'nan' if math.isnan(value) else f'{value:.9g}'
