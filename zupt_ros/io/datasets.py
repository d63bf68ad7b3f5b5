"""Real foot-IMU recordings (CSV, text, .mat) into one SI container, plus their ground truth.

Frames and units: every array an :class:`ImuRecording` holds is SI and in the sensor's own
right-handed axes, exactly as the device reported them (no mounting rotation is applied):
time in s, angular rate in rad/s, specific force (accelerometer output, +g on an up axis at
rest) in m/s^2. File units (deg/s, g, ms, sample indices) convert once, here, with the
constants of :mod:`zupt_ros.core.units`.

Quirks handled (each seen in the recordings of :data:`DATASETS`): rows with a non-increasing
time stamp (x-io duplicates) and non-finite or unparsable rows are dropped and counted; files
without a time column get ``t = i / rate``; multi-row headers are joined with ``/``; a wrong
unit declaration is caught from the data (|accel| at rest, gyro peak) with a ``ValueError``.

ROS-free: numpy, scipy and the standard library only.
"""

from __future__ import annotations

import csv
import inspect
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType, SimpleNamespace

import numpy as np

from zupt_ros.core.input_gate import (
    JUMP_CONFIRM_SAMPLES,
    REJECTION_REASONS,
    InputGate,
    estimate_rate_hz,
)
from zupt_ros.core.units import DEG_TO_RAD, STANDARD_GRAVITY_M_S2

__all__ = [
    'DATASETS',
    'DatasetEntry',
    'GcpTruth',
    'CsvStream',
    'ImuRecording',
    'MocapTruth',
    'StreamSummary',
    'check_rate',
    'check_units',
    'load_csv',
    'load_gaitmap_mocap',
    'load_koroglu_gcp',
    'load_koroglu_running_gcp',
    'load_mat',
    'load_preset',
    'load_umn_mocap',
]

GYRO_UNITS = {'deg/s': DEG_TO_RAD, 'rad/s': 1.0}
ACCEL_UNITS = {'g': STANDARD_GRAVITY_M_S2, 'm/s2': 1.0}
TIME_UNITS = {'s': 1.0, 'ms': 1e-3, 'us': 1e-6, 'ns': 1e-9, 'samples': None}
_ACCEL_UNIT_ALIASES = {'m/s^2': 'm/s2', 'm/s/s': 'm/s2', 'mps2': 'm/s2'}

# More than this share of rows stepping back in time means a wrong column, not a quirk.
_MAX_TIME_REVERSAL_FRACTION = 0.2
# More than this share of unparsable rows means a wrong delimiter/header, not a quirk.
_MAX_BAD_ROW_FRACTION = 0.5


@dataclass
class ImuRecording:
    """A strapdown IMU recording in SI units and the sensor's own axes.

    Attributes:
        t_s: (N,) float64 time stamps, s, strictly increasing.
        gyro_rad_s: (N, 3) angular rate, rad/s, sensor axes.
        accel_m_s2: (N, 3) specific force, m/s^2, sensor axes (+g on an up axis at rest).
        name: short label (e.g. ``short_walk`` or ``imu_sample_left``).
        source: where the samples came from (file path, bag topic).
        rate_hz: sample rate from the median time step, Hz (computed when None).
        dropped_duplicates: rows dropped because their time stamp did not increase.
        notes: free-form facts about the import (input units, other drop counts, frame id...).
    """

    t_s: np.ndarray
    gyro_rad_s: np.ndarray
    accel_m_s2: np.ndarray
    name: str = ''
    source: str = ''
    rate_hz: float | None = None
    dropped_duplicates: int = 0
    notes: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.t_s = np.ascontiguousarray(self.t_s, dtype=np.float64)
        self.gyro_rad_s = np.ascontiguousarray(self.gyro_rad_s, dtype=np.float64)
        self.accel_m_s2 = np.ascontiguousarray(self.accel_m_s2, dtype=np.float64)
        n = self.t_s.shape[0] if self.t_s.ndim == 1 else -1
        if n < 2:
            raise ValueError(
                f'ImuRecording needs a 1-D t_s with >= 2 samples, got {self.t_s.shape}'
            )
        for label, arr in (('gyro_rad_s', self.gyro_rad_s), ('accel_m_s2', self.accel_m_s2)):
            if arr.shape != (n, 3):
                raise ValueError(f'ImuRecording.{label} must have shape ({n}, 3), got {arr.shape}')
            if not np.isfinite(arr).all():
                raise ValueError(f'ImuRecording.{label} holds non-finite values')
        if not np.isfinite(self.t_s).all():
            raise ValueError('ImuRecording.t_s holds non-finite values')
        dt_s = np.diff(self.t_s)
        if not (dt_s > 0).all():
            first = int(np.argmax(dt_s <= 0)) + 1
            raise ValueError(f'ImuRecording.t_s must strictly increase (sample {first} does not)')
        if self.rate_hz is None:
            self.rate_hz = estimate_rate_hz(self.t_s)
        self.rate_hz = float(self.rate_hz)
        self.dropped_duplicates = int(self.dropped_duplicates)

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    @property
    def n_samples(self) -> int:
        """Number of samples N."""
        return len(self)

    @property
    def duration_s(self) -> float:
        """Time from the first to the last sample, s."""
        return float(self.t_s[-1] - self.t_s[0])


# ---------------------------------------------------------------------------------------------
# Cleaning and unit checks
# ---------------------------------------------------------------------------------------------


#: The input gate's value limits are off for files (the sensor is not known here).
_NO_LIMITS = SimpleNamespace(**dict.fromkeys(
    ('gyro_range_rad_s', 'accel_range_m_s2', 'gyro_hard_limit_rad_s', 'accel_hard_limit_m_s2',
     'gyro_clip_min_rad_s'), math.inf), gyro_clip_tolerance=0.0, gyro_clip_flat_s=math.inf,
    gyro_clip_shared_band=0.0, gyro_clip_band=0.0)
_LATE, _OUTLIER, _JUMP_START = (REJECTION_REASONS.index(r) + 1 for r in (
    'time_not_increasing', 'time_outlier', 'time_jump_start'))


class _RowCleaner:
    """Drops non-finite rows, then applies the time rules of the input gate (`InputGate`,
    the node's and zupt_replay's, value limits off) over consecutive blocks of one recording
    (the counts add up across blocks), keeping one increasing time line:

    - a row whose time is not after the last kept one's (a repeat, or a step back by up to the
      jump threshold, max(1 s, 100 periods)): dropped (``n_dropped``);
    - a row more than the threshold off the time line (a future or past stamp): dropped alone
      (``n_outliers``), the rows after it kept;
    - a time jump (`JUMP_CONFIRM_SAMPLES` consecutive rows off the line that follow each
      other; ``n_jumps``): forward, a gap, kept (with the rows before the confirming one,
      held until then; ``n_jump_start`` stays 0); backward (a restarted logger), dropped until
      the times pass the old line again, as the gate with ``input.reset_on_time_jump`` false
      (an `ImuRecording` holds one increasing time line);
    - a jump away from a line of fewer than `JUMP_CONFIRM_SAMPLES` kept rows (a bogus first
      stamp, either way): that line's rows are the outliers, dropped alone (within the block;
      the first block holds `STREAM_BLOCK_ROWS` rows), the new line kept from its first row."""

    def __init__(self, time_units: str | None = None) -> None:
        # ``time_units``: check the rate of the first block's times in these units first
        # (`check_rate`: stamps in the wrong unit are all off the time line, not outliers)
        self.time_units = time_units
        self.gate = InputGate(_NO_LIMITS, reset_on_time_jump=False)
        self.n_rows = self.n_finite = self.n_nonfinite = self.n_dropped = self.n_reversals = 0
        self.n_outliers = self.n_jump_start = 0
        self._line_kept = 0  # rows kept on the current time line

    @property
    def n_jumps(self) -> int:
        return self.gate.time_jumps

    def __call__(self, t_s: np.ndarray, gyro: np.ndarray, accel: np.ndarray):
        self.n_rows += int(t_s.shape[0])
        finite = (np.isfinite(t_s) & np.isfinite(gyro).all(axis=1)
                  & np.isfinite(accel).all(axis=1))
        self.n_nonfinite += int((~finite).sum())
        t_s, gyro, accel = t_s[finite], gyro[finite], accel[finite]
        self.n_finite += int(t_s.size)
        if t_s.size == 0:
            return t_s, gyro, accel
        if not self.gate.rate_hint_hz > 0 and t_s.size >= 2:
            rate = estimate_rate_hz(t_s)
            if self.time_units is not None:
                check_rate(rate, self.time_units)
            self.gate.rate_hint_hz = rate  # the threshold of the file's own rate from the start
        last = self.gate.t_last_s
        keep, codes, _ = self.gate.check_batch(t_s, gyro, accel)
        prev = 0
        for k, _way in self.gate.jump_rows:
            line = np.flatnonzero(keep[prev:k]) + prev
            if self._line_kept + line.size < JUMP_CONFIRM_SAMPLES:
                keep[line] = False  # the line left was the outlier
                self.n_outliers += int(line.size)
            self._line_kept, prev = 0, k
        self._line_kept += int(keep[prev:].sum())
        self.n_dropped += int((codes == _LATE).sum())
        self.n_outliers += int((codes == _OUTLIER).sum())
        self.n_jump_start += int((codes == _JUMP_START).sum())
        # rows dropped that step back from the last kept time before them
        kept_t = np.where(keep, t_s, -math.inf)
        before = np.maximum.accumulate(np.concatenate(
            ([-math.inf if last is None else last], kept_t)))[:-1]
        self.n_reversals += int((~keep & (t_s < before)).sum())
        return t_s[keep], gyro[keep], accel[keep]

    def notes(self) -> dict:
        """The time-rule counts for an import's notes."""
        return {'dropped_time_reversals': self.n_reversals,
                'dropped_time_outliers': self.n_outliers,
                'dropped_time_jump_start': self.n_jump_start, 'time_jumps': self.n_jumps}

    def check(self) -> None:
        bad = self.n_dropped + self.n_outliers + self.n_jump_start
        if bad > _MAX_TIME_REVERSAL_FRACTION * self.n_finite:
            raise ValueError(
                f'time stamps do not increase on {bad} of {self.n_finite} rows '
                f'({self.n_outliers} more than the jump threshold off the time line, '
                f'{self.n_jumps} time jump(s)); wrong time column or time units?'
            )


def _clean_rows(t_s: np.ndarray, gyro: np.ndarray, accel: np.ndarray, time_units=None):
    """Drop non-finite rows, then apply the time rules (`_RowCleaner`; ``time_units``: check
    the rate first, `check_rate`).

    Returns (t_s, gyro, accel, cleaner) with the cleaner's counts (``n_nonfinite``,
    ``n_dropped``, ``n_reversals``, ``notes()``).
    """
    cleaner = _RowCleaner(time_units)
    t_s, gyro, accel = cleaner(t_s, gyro, accel)
    cleaner.check()
    return t_s, gyro, accel, cleaner


#: Sample rates a foot IMU logs at; a time column giving a rate outside them has wrong units.
IMPORT_RATE_LIMITS_HZ = (10.0, 10000.0)
_TIME_UNIT_WORDS = {'s': 'seconds', 'ms': 'milliseconds', 'us': 'microseconds',
                    'ns': 'nanoseconds'}


def check_rate(rate_hz: float, time_units: str) -> None:
    """ValueError naming the likely time unit when the stamps, read in ``time_units``, give a
    rate outside `IMPORT_RATE_LIMITS_HZ` (e.g. milliseconds declared as seconds: 0.4 Hz)."""
    lo, hi = IMPORT_RATE_LIMITS_HZ
    if not math.isfinite(rate_hz) or lo <= rate_hz <= hi or time_units not in _TIME_UNIT_WORDS:
        return
    fits = []
    for unit in _TIME_UNIT_WORDS:
        rate = rate_hz * TIME_UNITS[time_units] / TIME_UNITS[unit]
        if lo <= rate <= hi:
            fits.append((abs(math.log(rate / 300.0)), unit, rate))
    if fits:
        _, unit, rate = min(fits)
        hint = (f'the stamps look like {_TIME_UNIT_WORDS[unit]} ({rate:.4g} Hz): use time '
                f'units {unit} (--time-units {unit})')
    else:
        hint = 'check the time column and its units'
    raise ValueError(f'time stamps read as {_TIME_UNIT_WORDS[time_units]} give a sample rate '
                     f'of {rate_hz:.4g} Hz, implausible for an IMU ({lo:g} Hz - {hi:g} Hz); '
                     f'{hint}')


def _rest_mask(gyro: np.ndarray) -> np.ndarray:
    """Samples whose |gyro| is in the lowest fifth: a units-agnostic stand-in for 'at rest'."""
    gyro_norm = np.linalg.norm(gyro, axis=1)
    return gyro_norm <= np.percentile(gyro_norm, 20.0)


def check_units(
    gyro_rad_s: np.ndarray,
    accel_m_s2: np.ndarray,
    *,
    gyro_units: str,
    accel_units: str,
) -> dict:
    """Check already-converted SI samples against the units they were declared in.

    Catches the usual mistakes: accel declared m/s^2 but in g (|a| at rest ~1 m/s^2) or
    declared g but in m/s^2 (~96 m/s^2 after conversion); gyro declared rad/s but in deg/s
    (peak > 50 rad/s) or declared deg/s but in rad/s (peak < 20 deg/s while the accelerometer
    shows clear motion). Raises ValueError with the likely fix; returns the figures used:
    ``accel_norm_at_rest_m_s2`` and ``gyro_peak_rad_s``.
    """
    rest = _rest_mask(gyro_rad_s)
    accel_norm = np.linalg.norm(accel_m_s2, axis=1)
    rest_norm_m_s2 = float(np.median(accel_norm[rest]))
    ratio = rest_norm_m_s2 / STANDARD_GRAVITY_M_S2
    g_per_mps2 = STANDARD_GRAVITY_M_S2
    if not 0.7 <= ratio <= 1.3:
        if accel_units == 'm/s2' and 0.7 / g_per_mps2 <= ratio <= 1.3 / g_per_mps2:
            hint = 'the file looks like it is in g: use accel units g'
        elif accel_units == 'g' and 0.7 * g_per_mps2 <= ratio <= 1.3 * g_per_mps2:
            hint = 'the file looks like it is in m/s^2: use accel units m/s2'
        else:
            hint = 'expected about 9.8 m/s^2; check the accel columns and units'
        raise ValueError(
            f'accel units {accel_units!r} look wrong: median |accel| at rest is '
            f'{rest_norm_m_s2:.3g} m/s^2 after conversion ({hint})'
        )
    gyro_peak_rad_s = float(np.percentile(np.linalg.norm(gyro_rad_s, axis=1), 99.9))
    motion_m_s2 = float(np.percentile(np.abs(accel_norm - rest_norm_m_s2), 99.0))
    if gyro_peak_rad_s > 50.0:
        hint = (
            'the file looks like it is in deg/s: use gyro units deg/s'
            if gyro_units == 'rad/s'
            else 'implausibly fast for a human foot; check the gyro columns and units'
        )
        raise ValueError(
            f'gyro units {gyro_units!r} look wrong: peak |gyro| is {gyro_peak_rad_s:.3g} rad/s '
            f'after conversion ({hint})'
        )
    if gyro_units == 'deg/s' and gyro_peak_rad_s < 20.0 * DEG_TO_RAD and motion_m_s2 > 5.0:
        raise ValueError(
            f"gyro units 'deg/s' look wrong: peak |gyro| is only {gyro_peak_rad_s:.3g} rad/s "
            'while the accelerometer shows walking (the file looks like it is in rad/s: '
            'use gyro units rad/s)'
        )
    return {'accel_norm_at_rest_m_s2': rest_norm_m_s2, 'gyro_peak_rad_s': gyro_peak_rad_s}


def _build_recording(
    t_raw_s: np.ndarray,
    gyro_raw: np.ndarray,
    accel_raw: np.ndarray,
    *,
    gyro_units: str,
    accel_units: str,
    name: str,
    source: str,
    notes: dict,
    check: bool,
    time_units: str | None = None,
) -> ImuRecording:
    """Convert to SI once, clean, check units and wrap into an ImuRecording (``time_units``:
    check the rate in them, `check_rate`, before the time rules)."""
    gyro_units = _norm_gyro_units(gyro_units)
    accel_units = _norm_accel_units(accel_units)
    gyro = np.asarray(gyro_raw, dtype=np.float64) * GYRO_UNITS[gyro_units]
    accel = np.asarray(accel_raw, dtype=np.float64) * ACCEL_UNITS[accel_units]
    n_rows = int(np.asarray(t_raw_s).shape[0])
    t_s, gyro, accel, cleaner = _clean_rows(np.asarray(t_raw_s, dtype=np.float64), gyro, accel,
                                            time_units)
    n_nonfinite, n_dup = cleaner.n_nonfinite, cleaner.n_dropped
    if n_rows and n_nonfinite > _MAX_BAD_ROW_FRACTION * n_rows:
        raise ValueError(
            f'{n_nonfinite} of {n_rows} rows are empty, unparsable or non-finite in the chosen '
            'columns (wrong delimiter, header rows or columns?)'
        )
    if t_s.size < 2:
        raise ValueError(f'fewer than 2 usable samples in {source}')
    notes = dict(notes)
    notes.update(
        {
            'input_gyro_units': gyro_units,
            'input_accel_units': accel_units,
            'rows_read': n_rows,
            'dropped_nonfinite': n_nonfinite,
            **cleaner.notes(),
        }
    )
    if check:
        notes.update(check_units(gyro, accel, gyro_units=gyro_units, accel_units=accel_units))
    return ImuRecording(
        t_s=t_s,
        gyro_rad_s=gyro,
        accel_m_s2=accel,
        name=name,
        source=source,
        dropped_duplicates=n_dup,
        notes=notes,
    )


def _norm_gyro_units(units: str) -> str:
    key = str(units).strip().lower()
    if key not in GYRO_UNITS:
        raise ValueError(f'gyro units must be one of {sorted(GYRO_UNITS)}, got {units!r}')
    return key


def _norm_accel_units(units: str) -> str:
    key = str(units).strip().lower()
    key = _ACCEL_UNIT_ALIASES.get(key, key)
    if key not in ACCEL_UNITS:
        raise ValueError(f'accel units must be one of {sorted(ACCEL_UNITS)}, got {units!r}')
    return key


# ---------------------------------------------------------------------------------------------
# Generic delimited-text reader
# ---------------------------------------------------------------------------------------------


def _is_number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def _split_lines(lines: Sequence[str], delimiter: str | None) -> list[list[str]]:
    if delimiter is None:
        return [line.split() for line in lines]
    return list(csv.reader(lines, delimiter=delimiter))


def _count_header_rows(rows: Sequence[Sequence[str]], names=()) -> int:
    """Leading header rows: a row is a header when none of its cells parses as a number, or
    when it holds one of the column ``names`` asked for. A data row with one bad cell is a
    (bad) data row, not a header."""
    wanted = {str(n).strip() for n in names if isinstance(n, str)}
    count = 0
    for row in rows:
        cells = [c.strip() for c in row if c.strip()]
        if any(_is_number(c) for c in cells) and not wanted.intersection(cells):
            break
        count += 1
    return count


def _read_table(path: Path, header_rows: int | None, delimiter: str | None, wanted=()):
    """Read a delimited numeric table.

    Returns (column_names, data) where data is an (n_rows, n_cols) float64 array with NaN in
    empty, missing or unparsable cells. Header rows (auto-detected when None, see
    `_count_header_rows`) are joined per column with '/'.
    """
    if not path.exists():
        raise FileNotFoundError(f'input file not found: {path}')
    if path.is_dir():
        raise ValueError(f'input is a directory, not a data file: {path}')
    try:
        text = path.read_text(encoding='utf-8-sig')
    except UnicodeDecodeError as err:
        raise ValueError(f'{path} is not a text file ({err.reason})') from None
    lines = [line for line in text.splitlines() if line.strip() and not line.startswith('#')]
    if header_rows is None:
        header_rows = _count_header_rows(_split_lines(lines[:5], delimiter), names=wanted)
    if header_rows < 0:
        raise ValueError(f'header_rows must be >= 0, got {header_rows}')
    head = _split_lines(lines[:header_rows], delimiter)
    body = lines[header_rows:]
    if not body:
        raise ValueError(f'no data rows in {path}')
    data = None
    try:
        data = np.loadtxt(body, delimiter=delimiter, ndmin=2, dtype=np.float64)
    except ValueError:
        rows = _split_lines(body, delimiter)
        n_cols = max(len(r) for r in rows)
        data = np.full((len(rows), n_cols), np.nan)
        for i, row in enumerate(rows):
            for j, cell in enumerate(row):
                try:
                    data[i, j] = float(cell)
                except ValueError:
                    pass
    n_cols = data.shape[1]
    names = []
    for j in range(n_cols):
        parts = [r[j].strip() if j < len(r) else '' for r in head]
        names.append('/'.join(parts))
    return names, data


def _resolve_column(spec: int | str, names: Sequence[str], n_cols: int, path: Path) -> int:
    """Column index of an integer index or a header name (exact, then case-insensitive)."""
    if isinstance(spec, (int, np.integer)) and not isinstance(spec, bool):
        index = int(spec)
        if not -n_cols <= index < n_cols:
            raise ValueError(
                f'column index {index} out of range: {path.name} has {n_cols} columns'
            )
        return index % n_cols
    label = str(spec).strip()
    if label in names:
        return names.index(label)
    folded = [n.lower() for n in names]
    if label.lower() in folded:
        return folded.index(label.lower())
    if not any(names):
        raise ValueError(f'{path.name} has no header row: give columns as integer indices')
    shown = ', '.join(repr(n) for n in names[:16]) + (', ...' if len(names) > 16 else '')
    raise ValueError(f'column {label!r} not found in {path.name}; columns are: {shown}')


def _three_columns(specs, label: str) -> list:
    specs = list(specs)
    if len(specs) != 3:
        raise ValueError(f'{label} needs exactly 3 columns (x, y, z), got {len(specs)}')
    return specs


def load_csv(
    path: str | Path,
    *,
    gyro_columns: Sequence[int | str],
    accel_columns: Sequence[int | str],
    gyro_units: str,
    accel_units: str,
    time_column: int | str | None = None,
    time_units: str = 's',
    rate_hz: float | None = None,
    header_rows: int | None = None,
    delimiter: str | None = ',',
    name: str | None = None,
    check: bool = True,
    notes: Mapping | None = None,
) -> ImuRecording:
    """Load a delimited text IMU log into an :class:`ImuRecording` (SI, sensor axes).

    Columns are header names or integer indices (x, y, z order). Without a time column,
    ``rate_hz`` is required and t = i / rate_hz (i = raw row index, so dropped rows keep the
    timing). ``time_units`` is one of s, ms, us, ns or 'samples' (an index column; needs
    ``rate_hz``). ``header_rows=None`` auto-detects leading non-numeric rows; multi-row headers
    are joined with '/'. ``delimiter=None`` splits on whitespace. ``check=False`` skips the
    wrong-units detection of :func:`check_units`.
    """
    path = Path(path)
    gyro_columns, accel_columns, wanted = _csv_options(gyro_columns, accel_columns,
                                                       time_column, time_units, rate_hz)
    names, data = _read_table(path, header_rows, delimiter, wanted=wanted)
    n_cols = data.shape[1]
    gyro_idx = [_resolve_column(c, names, n_cols, path) for c in gyro_columns]
    accel_idx = [_resolve_column(c, names, n_cols, path) for c in accel_columns]
    time_idx = None if time_column is None else _resolve_column(time_column, names, n_cols, path)
    extra = dict(notes or {})
    extra.update(_csv_notes(names, gyro_idx, accel_idx, time_idx, time_units, rate_hz))
    if time_idx is None:
        t_raw_s = np.arange(data.shape[0], dtype=np.float64) / rate_hz
    elif time_units == 'samples':
        t_raw_s = data[:, time_idx] / rate_hz
    else:
        t_raw_s = data[:, time_idx] * TIME_UNITS[time_units]
    rec = _build_recording(
        t_raw_s,
        data[:, gyro_idx],
        data[:, accel_idx],
        gyro_units=gyro_units,
        accel_units=accel_units,
        name=name if name is not None else path.stem,
        source=str(path),
        notes=extra,
        check=check,
        time_units=time_units if check and time_column is not None else None,
    )
    if check and time_column is not None:
        check_rate(rec.rate_hz, time_units)
    return rec


def _csv_options(gyro_columns, accel_columns, time_column, time_units, rate_hz):
    """The column and time arguments of `load_csv` / `CsvStream`, checked: (gyro columns,
    accel columns, every column wanted)."""
    gyro_columns = _three_columns(gyro_columns, 'gyro_columns')
    accel_columns = _three_columns(accel_columns, 'accel_columns')
    if time_units not in TIME_UNITS:
        raise ValueError(f'time units must be one of {sorted(TIME_UNITS)}, got {time_units!r}')
    if rate_hz is not None and not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f'rate_hz must be a positive number, got {rate_hz!r}')
    if time_column is None and rate_hz is None:
        raise ValueError('a file without a time column needs rate_hz (t = i / rate_hz)')
    if time_units == 'samples' and time_column is not None and rate_hz is None:
        raise ValueError("time_units='samples' needs rate_hz")
    wanted = [*gyro_columns, *accel_columns, *([] if time_column is None else [time_column])]
    return gyro_columns, accel_columns, wanted


def _csv_notes(names, gyro_idx, accel_idx, time_idx, time_units, rate_hz) -> dict:
    """The notes of a CSV read: where the time comes from, the columns used."""
    notes = {}
    if time_idx is None:
        notes['time_source'] = f'row index / {rate_hz:g} Hz'
    else:
        label = names[time_idx] or time_idx
        notes['time_source'] = (f'column {label} (samples) / {rate_hz:g} Hz'
                                if time_units == 'samples' else
                                f'column {label} ({time_units})')
        if rate_hz is not None:
            notes['nominal_rate_hz'] = float(rate_hz)
    notes['columns'] = {'gyro': [names[i] or i for i in gyro_idx],
                        'accel': [names[i] or i for i in accel_idx]}
    return notes


#: Rows per block of `CsvStream` and rows kept for its unit check (evenly spaced over the file).
STREAM_BLOCK_ROWS = 65536
_STREAM_SAMPLE_ROWS = 65536


@dataclass
class StreamSummary:
    """What a finished `CsvStream` read: the figures of an `ImuRecording` without its arrays."""

    name: str
    source: str
    n_samples: int
    t_first_s: float
    t_last_s: float
    rate_hz: float
    dropped_duplicates: int
    notes: dict

    def __len__(self) -> int:
        return self.n_samples

    @property
    def duration_s(self) -> float:
        return self.t_last_s - self.t_first_s


class CsvStream:
    """A delimited IMU log read in blocks of `STREAM_BLOCK_ROWS` rows: memory does not grow
    with the file's length.

    Same arguments and rules as :func:`load_csv` (header detection, columns, units, cleaning,
    counts). Iterating yields cleaned SI blocks ``(t_s, gyro_rad_s, accel_m_s2)`` (sensor axes);
    `finish` then runs the whole-file checks (bad-row and time-reversal fractions, units on an
    evenly spaced subsample of `_STREAM_SAMPLE_ROWS` rows) and returns a `StreamSummary`.
    The time-unit check (`check_rate`) runs on the first block, before anything is written.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        gyro_columns: Sequence[int | str],
        accel_columns: Sequence[int | str],
        gyro_units: str,
        accel_units: str,
        time_column: int | str | None = None,
        time_units: str = 's',
        rate_hz: float | None = None,
        header_rows: int | None = None,
        delimiter: str | None = ',',
        name: str | None = None,
        check: bool = True,
        block_rows: int = STREAM_BLOCK_ROWS,
    ) -> None:
        self.path = path = Path(path)
        gyro_columns, accel_columns, wanted = _csv_options(gyro_columns, accel_columns,
                                                           time_column, time_units, rate_hz)
        if header_rows is not None and header_rows < 0:
            raise ValueError(f'header_rows must be >= 0, got {header_rows}')
        self.gyro_scale = GYRO_UNITS[_norm_gyro_units(gyro_units)]
        self.accel_scale = ACCEL_UNITS[_norm_accel_units(accel_units)]
        self.gyro_units, self.accel_units = _norm_gyro_units(gyro_units), \
            _norm_accel_units(accel_units)
        self.time_units, self.rate_hz_given, self.check = time_units, rate_hz, check
        self.delimiter, self.block_rows = delimiter, int(block_rows)
        self.name = name if name is not None else path.stem
        if not path.exists():
            raise FileNotFoundError(f'input file not found: {path}')
        if path.is_dir():
            raise ValueError(f'input is a directory, not a data file: {path}')
        self._fh = open(path, encoding='utf-8-sig', newline='')  # noqa: SIM115 - closed by us
        try:
            self._lines = self._data_lines()
            peek = [line for _, line in zip(range(5), self._lines, strict=False)]
            if header_rows is None:
                header_rows = _count_header_rows(_split_lines(peek, delimiter), names=wanted)
            while len(peek) < header_rows + 1:
                more = next(self._lines, None)
                if more is None:
                    break
                peek.append(more)
            head = _split_lines(peek[:header_rows], delimiter)
            self._pending = peek[header_rows:]
            if not self._pending:
                raise ValueError(f'no data rows in {path}')
            n_cols = max(len(r) for r in [*head, *_split_lines(self._pending, delimiter)])
            names = ['/'.join(r[j].strip() if j < len(r) else '' for r in head)
                     for j in range(n_cols)]
            self.gyro_idx = [_resolve_column(c, names, n_cols, path) for c in gyro_columns]
            self.accel_idx = [_resolve_column(c, names, n_cols, path) for c in accel_columns]
            self.time_idx = (None if time_column is None
                             else _resolve_column(time_column, names, n_cols, path))
        except BaseException:
            self.close()
            raise
        self.notes = _csv_notes(names, self.gyro_idx, self.accel_idx, self.time_idx,
                                time_units, rate_hz)
        self._cleaner = _RowCleaner(time_units if check and self.time_idx is not None
                                    else None)
        self._rates_hz: list[float] = []
        self._sample_i: list[np.ndarray] = []
        self._sample_g: list[np.ndarray] = []
        self._sample_a: list[np.ndarray] = []
        self._sample_n = self._seen = 0
        self._stride = 1
        self._n_out = 0
        self._t_first_s = self._t_last_s = math.nan

    def _data_lines(self):
        try:
            for line in self._fh:
                if line.strip() and not line.startswith('#'):
                    yield line.rstrip('\r\n')
        except UnicodeDecodeError as err:
            raise ValueError(f'{self.path} is not a text file ({err.reason})') from None

    def close(self) -> None:
        self._fh.close()

    def _parse(self, lines: list[str]) -> np.ndarray:
        try:
            return np.loadtxt(lines, delimiter=self.delimiter, ndmin=2, dtype=np.float64)
        except ValueError:
            rows = _split_lines(lines, self.delimiter)
            data = np.full((len(rows), max(len(r) for r in rows)), np.nan)
            for i, row in enumerate(rows):
                for j, cell in enumerate(row):
                    try:
                        data[i, j] = float(cell)
                    except ValueError:
                        pass
            return data

    def _raw_blocks(self):
        row0 = 0
        while True:
            lines = self._pending
            self._pending = []
            lines.extend(line for _, line in zip(range(self.block_rows - len(lines)),
                                                 self._lines, strict=False))
            if not lines:
                return
            data = self._parse(lines)
            need = max([*self.gyro_idx, *self.accel_idx, self.time_idx or 0]) + 1
            if data.shape[1] < need:
                data = np.hstack([data, np.full((data.shape[0], need - data.shape[1]), np.nan)])
            if self.time_idx is None:
                t_s = (row0 + np.arange(data.shape[0], dtype=np.float64)) / self.rate_hz_given
            elif self.time_units == 'samples':
                t_s = data[:, self.time_idx] / self.rate_hz_given
            else:
                t_s = data[:, self.time_idx] * TIME_UNITS[self.time_units]
            row0 += data.shape[0]
            yield (t_s, data[:, self.gyro_idx] * self.gyro_scale,
                   data[:, self.accel_idx] * self.accel_scale)

    def _keep_sample(self, gyro: np.ndarray, accel: np.ndarray) -> None:
        """Rows whose index in the cleaned stream is a multiple of `_stride`; the stride
        doubles whenever more than `_STREAM_SAMPLE_ROWS` are kept (evenly spaced, bounded)."""
        index = self._seen + np.arange(gyro.shape[0])
        self._seen += gyro.shape[0]
        keep = index % self._stride == 0
        self._sample_i.append(index[keep])
        self._sample_g.append(gyro[keep])
        self._sample_a.append(accel[keep])
        self._sample_n += int(keep.sum())
        while self._sample_n > _STREAM_SAMPLE_ROWS:
            self._stride *= 2
            i, g, a = (np.concatenate(x) for x in (self._sample_i, self._sample_g,
                                                    self._sample_a))
            keep = i % self._stride == 0
            self._sample_i, self._sample_g, self._sample_a = [i[keep]], [g[keep]], [a[keep]]
            self._sample_n = int(keep.sum())

    def __iter__(self):
        try:
            for t_s, gyro, accel in self._raw_blocks():
                t_s, gyro, accel = self._cleaner(t_s, gyro, accel)
                if t_s.size == 0:
                    continue
                if t_s.size >= 2:
                    rate = estimate_rate_hz(t_s)
                    if self.check and self.time_idx is not None and not self._rates_hz:
                        check_rate(rate, self.time_units)
                    if math.isfinite(rate):
                        self._rates_hz.append(rate)
                self._keep_sample(gyro, accel)
                if self._n_out == 0:
                    self._t_first_s = float(t_s[0])
                self._t_last_s = float(t_s[-1])
                self._n_out += int(t_s.size)
                yield t_s, gyro, accel
        finally:
            self.close()

    def finish(self) -> StreamSummary:
        """The whole-file checks of :func:`load_csv` after the last block; ValueError."""
        c = self._cleaner
        if c.n_rows and c.n_nonfinite > _MAX_BAD_ROW_FRACTION * c.n_rows:
            raise ValueError(
                f'{c.n_nonfinite} of {c.n_rows} rows are empty, unparsable or non-finite in the '
                'chosen columns (wrong delimiter, header rows or columns?)'
            )
        c.check()
        if self._n_out < 2:
            raise ValueError(f'fewer than 2 usable samples in {self.path}')
        notes = dict(self.notes)
        notes.update({'input_gyro_units': self.gyro_units, 'input_accel_units': self.accel_units,
                      'rows_read': c.n_rows, 'dropped_nonfinite': c.n_nonfinite,
                      **c.notes()})
        if self.check:
            notes.update(check_units(np.concatenate(self._sample_g),
                                     np.concatenate(self._sample_a),
                                     gyro_units=self.gyro_units, accel_units=self.accel_units))
        rate_hz = (float(np.median(self._rates_hz)) if self._rates_hz
                   else (self._n_out - 1) / (self._t_last_s - self._t_first_s))
        return StreamSummary(name=self.name, source=str(self.path), n_samples=self._n_out,
                             t_first_s=self._t_first_s, t_last_s=self._t_last_s,
                             rate_hz=rate_hz, dropped_duplicates=c.n_dropped, notes=notes)


# ---------------------------------------------------------------------------------------------
# .mat files (Koroglu LLIO style: imu_data N x 6 = accel then gyro, timestamps)
# ---------------------------------------------------------------------------------------------


def load_mat(
    path: str | Path,
    *,
    accel_units: str = 'm/s2',
    gyro_units: str = 'rad/s',
    rate_hz: float | None = None,
    name: str | None = None,
    check: bool = True,
) -> ImuRecording:
    """Load a MATLAB file holding ``imu_data`` (N x 6: ax, ay, az, wx, wy, wz) and, if present,
    ``timestamps`` (N, s); without timestamps ``rate_hz`` is required. This is the layout of
    Koroglu's ``*_LLIO.mat`` files (m/s^2 and rad/s, the defaults).
    """
    from scipy.io import loadmat  # local import: scipy.io is only needed for .mat input

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f'input file not found: {path}')
    try:
        content = loadmat(path)
    except NotImplementedError:
        raise ValueError(f'{path.name}: MATLAB v7.3 (HDF5) files are not supported') from None
    except (ValueError, OSError, TypeError) as err:
        raise ValueError(f'{path.name} is not a readable MATLAB file: {err}') from None
    if 'imu_data' not in content:
        keys = sorted(k for k in content if not k.startswith('__'))
        raise ValueError(f"{path.name} has no 'imu_data' variable (variables: {keys})")
    imu = np.asarray(content['imu_data'], dtype=np.float64)
    if imu.ndim != 2 or 6 not in imu.shape:
        raise ValueError(f"{path.name}: 'imu_data' must be N x 6, got {imu.shape}")
    if imu.shape[1] != 6:
        imu = imu.T
    if 'timestamps' in content:
        t_raw_s = np.asarray(content['timestamps'], dtype=np.float64).ravel()
        if t_raw_s.size != imu.shape[0]:
            raise ValueError(
                f"{path.name}: 'timestamps' has {t_raw_s.size} values for {imu.shape[0]} samples"
            )
        time_source = "variable 'timestamps' (s)"
    elif rate_hz is not None:
        t_raw_s = np.arange(imu.shape[0], dtype=np.float64) / rate_hz
        time_source = f'row index / {rate_hz:g} Hz'
    else:
        raise ValueError(f"{path.name} has no 'timestamps': give rate_hz")
    return _build_recording(
        t_raw_s,
        imu[:, 3:6],
        imu[:, 0:3],
        gyro_units=gyro_units,
        accel_units=accel_units,
        name=name if name is not None else path.stem,
        source=str(path),
        notes={'time_source': time_source, 'format': 'mat imu_data (accel, gyro)'},
        check=check,
    )


# ---------------------------------------------------------------------------------------------
# Presets for the known recordings
# ---------------------------------------------------------------------------------------------

XIO_RATE_HZ = 400.0  # nominal (gait_tracking.py); the device time stamps give ~398.3 Hz
OPENSHOE_RATE_HZ = 820.0  # OpenShoe settings.m: Ts = 1/820
GAITMAP_RATE_HZ = 204.8  # NilsPod
KOROGLU_GRAVITY_NOTE = 'author loader uses g = 9.8029 m/s^2; here g = 9.80665 converts g to m/s^2'


def _load_xio(path: Path, *, name=None, check=True) -> ImuRecording:
    """x-io NGIMU walks: Time (s), Gyroscope X/Y/Z (deg/s), Accelerometer X/Y/Z (g)."""
    return load_csv(
        path,
        time_column='Time (s)',
        gyro_columns=[f'Gyroscope {a} (deg/s)' for a in 'XYZ'],
        accel_columns=[f'Accelerometer {a} (g)' for a in 'XYZ'],
        gyro_units='deg/s',
        accel_units='g',
        header_rows=1,
        name=name,
        check=check,
        notes={'preset': 'xio', 'nominal_rate_hz': XIO_RATE_HZ},
    )


def _load_openshoe(path: Path, *, rate_hz=OPENSHOE_RATE_HZ, name=None, check=True):
    """OpenShoe text: no header, ax, ay, az (m/s^2), wx, wy, wz (rad/s), no time (820 Hz)."""
    return load_csv(
        path,
        accel_columns=[0, 1, 2],
        gyro_columns=[3, 4, 5],
        accel_units='m/s2',
        gyro_units='rad/s',
        rate_hz=rate_hz,
        header_rows=0,
        name=name,
        check=check,
        notes={'preset': 'openshoe'},
    )


def _load_gaitmap(path: Path, *, foot: str | None = None, rate_hz=GAITMAP_RATE_HZ, name=None,
                  check=True) -> ImuRecording:
    """gaitmap example CSVs: two-row header (sensor, axis), both feet, acc m/s^2, gyr deg/s.

    The first column is a sample index in ``imu_sample.csv`` and seconds in the stair files;
    integers stepping by 1 are taken as samples at ``rate_hz``.
    """
    if foot not in ('left', 'right'):
        raise ValueError(
            f"gaitmap files hold both feet: pass foot='left' or 'right' (got {foot!r})"
        )
    path = Path(path)
    names, data = _read_table(path, 2, ',')
    col0 = data[:, 0]
    steps = np.diff(col0[np.isfinite(col0)])
    is_index = bool(np.all(col0[np.isfinite(col0)] == np.round(col0[np.isfinite(col0)])))
    is_index = is_index and steps.size > 0 and float(np.median(steps)) == 1.0
    sensor = f'{foot}_sensor'
    return load_csv(
        path,
        time_column=0,
        time_units='samples' if is_index else 's',
        rate_hz=rate_hz if is_index else None,
        gyro_columns=[f'{sensor}/gyr_{a}' for a in 'xyz'],
        accel_columns=[f'{sensor}/acc_{a}' for a in 'xyz'],
        gyro_units='deg/s',
        accel_units='m/s2',
        header_rows=2,
        name=name if name is not None else f'{path.stem}_{foot}',
        check=check,
        notes={'preset': 'gaitmap', 'foot': foot, 'nominal_rate_hz': GAITMAP_RATE_HZ},
    )


def _find_suffix(names: Sequence[str], suffix: str) -> str | None:
    """The header name equal to ``suffix`` or ending in ``:suffix`` (SensorConnect style)."""
    for n in names:
        if n == suffix or n.endswith(':' + suffix):
            return n
    return None


def _load_koroglu(path: Path, *, variant: str = 'auto', name=None, check=True) -> ImuRecording:
    """MicroStrain SensorConnect CSV (Koroglu hallway walks).

    variant 'scaled' (exp <= 40): ``...:scaledAccelX/Y/Z`` in g, ``...:scaledGyroX/Y/Z`` rad/s;
    variant 'estimated' (exp >= 41): ``...:estCompensatedAccelX/Y/Z`` m/s^2 (gravity kept),
    ``...:estAngularRateX/Y/Z`` rad/s, rows flagged invalid in a matching ``valid`` column are
    dropped. 'auto' picks scaled when present. Time column ``Time`` in s, native rate kept.
    """
    path = Path(path)
    names, data = _read_table(path, 1, ',')
    has_scaled = _find_suffix(names, 'scaledAccelX') is not None
    has_est = _find_suffix(names, 'estCompensatedAccelX') is not None
    if variant == 'auto':
        variant = 'scaled' if has_scaled else 'estimated'
    if variant == 'scaled':
        accel_fields, gyro_fields, accel_units = ('scaledAccel', 'scaledGyro', 'g')
    elif variant == 'estimated':
        accel_fields, gyro_fields, accel_units = ('estCompensatedAccel', 'estAngularRate', 'm/s2')
    else:
        raise ValueError(
            f"koroglu variant must be 'auto', 'scaled' or 'estimated', got {variant!r}"
        )
    if not (has_scaled or has_est):
        raise ValueError(
            f'{path.name} has neither scaledAccelX nor estCompensatedAccelX columns '
            '(not a SensorConnect IMU log?)'
        )
    accel_cols, gyro_cols = [], []
    for fields, out in ((accel_fields, accel_cols), (gyro_fields, gyro_cols)):
        for axis in 'XYZ':
            col = _find_suffix(names, fields + axis)
            if col is None:
                raise ValueError(f'{path.name} has no {fields + axis} column ({variant} variant)')
            out.append(col)
    extra = {'preset': 'koroglu', 'variant': variant, 'gravity_note': KOROGLU_GRAVITY_NOTE}
    time_name = _find_suffix(names, 'Time')
    if time_name is None:
        raise ValueError(f'{path.name} has no Time column')
    t_col = data[:, names.index(time_name)].copy()
    # SensorConnect marks estimator outputs with '<field>:valid' style flags; drop invalid rows.
    valid_cols = [
        j
        for j, n in enumerate(names)
        if 'valid' in n.lower() and any(f in n for f in (accel_fields, gyro_fields))
    ]
    if valid_cols:
        invalid = (data[:, valid_cols] == 0).any(axis=1)
        extra['dropped_invalid_flag'] = int(invalid.sum())
        t_col[invalid] = np.nan
    return _build_recording(
        t_col,
        data[:, [names.index(c) for c in gyro_cols]],
        data[:, [names.index(c) for c in accel_cols]],
        gyro_units='rad/s',
        accel_units=accel_units,
        name=name if name is not None else path.stem,
        source=str(path),
        notes={**extra, 'time_source': f'column {time_name} (s)'},
        check=check,
    )


UMN_RATE_HZ = 60.0  # customized_all_*_imu.yaml update_rate; runZuptFgo.py dt = 1/60


def _load_koroglu_running(path: Path, *, name=None, check=True) -> ImuRecording:
    """Koroglu GDLBIO runs (``SensorConnectData_N_GDLBIO.mat``): ``imu_data`` accel m/s^2 then
    gyro rad/s, ``timestamps`` s, 200 Hz (the layout of :func:`load_mat`)."""
    rec = load_mat(path, name=name, check=check)
    rec.notes['preset'] = 'koroglu_running'
    return rec


def _load_umn(path: Path, *, foot: str | None = None, name=None, check=True) -> ImuRecording:
    """UMN dual-foot CSV (``imuMeasLeft.csv`` / ``imuMeasRight.csv``, one foot per file;
    ``foot`` only labels it): time_index (samples at 60 Hz), acc_x..z m/s^2, gyro_x..z rad/s
    (is_zero_vel, the authors' detector, is ignored)."""
    return load_csv(
        path,
        time_column='time_index',
        time_units='samples',
        rate_hz=UMN_RATE_HZ,
        gyro_columns=[f'gyro_{a}' for a in 'xyz'],
        accel_columns=[f'acc_{a}' for a in 'xyz'],
        gyro_units='rad/s',
        accel_units='m/s2',
        header_rows=1,
        name=name,
        check=check,
        notes={'preset': 'umn', 'foot': foot, 'nominal_rate_hz': UMN_RATE_HZ},
    )


PRESETS = {
    'xio': _load_xio,
    'openshoe': _load_openshoe,
    'gaitmap': _load_gaitmap,
    'koroglu': _load_koroglu,
    'koroglu_running': _load_koroglu_running,
    'umn': _load_umn,
}


def load_preset(name: str, path: str | Path, **kw) -> ImuRecording:
    """Load one of the known recording formats: 'xio', 'openshoe', 'gaitmap', 'koroglu',
    'koroglu_running' (GDLBIO .mat), 'umn' (dual-foot CSV, 60 Hz).

    Keyword arguments: all take ``name`` and ``check``; 'openshoe' takes ``rate_hz``
    (default 820); 'gaitmap' requires ``foot`` ('left'|'right') and takes ``rate_hz``
    (default 204.8, used when the first column is a sample index); 'koroglu' takes
    ``variant`` ('auto'|'scaled'|'estimated').
    """
    if name not in PRESETS:
        raise ValueError(f'unknown preset {name!r}; presets are: {", ".join(sorted(PRESETS))}')
    path = Path(path)
    loader = PRESETS[name]
    try:
        inspect.signature(loader).bind(path, **kw)
    except TypeError as err:
        raise ValueError(f'preset {name!r}: {err}') from None
    if not path.exists():
        raise FileNotFoundError(f'input file not found: {path}')
    return loader(path, **kw)


# ---------------------------------------------------------------------------------------------
# Ground truth
# ---------------------------------------------------------------------------------------------


@dataclass
class GcpTruth:
    """Koroglu per-stride footprint ground truth ("ground control points"), 2-D.

    Attributes:
        stride_number: (K,) stride numbers, 0 = the start position (0, 0).
        imu_index: (K,) IMU sample index (row of the raw SensorConnect CSV) of each stride,
            -1 when unknown (a .mat without its stride CSV).
        t_s: (K,) IMU time of each stride, s (NaN when unknown).
        xy_m: (K, 2) floor position, m.
        frame: 'gcp_mat' (the .mat GCP_meters, raw floor-tile frame) or 'pyshoe_nav' (the
            stride CSV, a rotated *and mirrored* copy: det = -1 with respect to GCP_meters).
        exist_and_correct: the .mat GCP_exist_and_correct flag (True for a CSV).
        tile_edge_length_m: floor tile edge used for the measurement (NaN if unknown).
    """

    stride_number: np.ndarray
    imu_index: np.ndarray
    t_s: np.ndarray
    xy_m: np.ndarray
    frame: str
    exist_and_correct: bool
    tile_edge_length_m: float
    source: str = ''


def _koroglu_stride_csv_for(mat_path: Path) -> Path:
    return mat_path.parent.parent / 'stride_gcp_csv' / (
        f'{mat_path.stem}_strideIndex_timestamp_gcpX_gcpY.csv'
    )


def _read_stride_csv(path: Path) -> np.ndarray:
    names, data = _read_table(path, 1, ',')
    expected = ['strideIndex', 'timestamp', 'gcpX', 'gcpY']
    if names[:4] != expected:
        raise ValueError(f'{path.name}: expected columns {expected}, got {names}')
    if not np.isfinite(data[:, :4]).all():
        raise ValueError(f'{path.name}: non-finite values in the stride table')
    return data[:, :4]


def load_koroglu_gcp(path: str | Path) -> GcpTruth:
    """Koroglu stride ground truth from ``SensorConnectData_NN.mat`` or its stride CSV.

    From the .mat: ``GCP_meters`` (K x 2, m, frame 'gcp_mat'), ``GCP_stride_numbers``,
    ``GCP_exist_and_correct``, ``tile_edge_length``; the IMU index and time of each stride
    come from the sibling ``../stride_gcp_csv/<stem>_strideIndex_timestamp_gcpX_gcpY.csv``
    when present. From the CSV alone: index, time and the CSV's (rotated, mirrored) x/y.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f'ground-truth file not found: {path}')
    if path.suffix.lower() == '.csv':
        table = _read_stride_csv(path)
        k = table.shape[0]
        return GcpTruth(
            stride_number=np.arange(k),
            imu_index=table[:, 0].astype(np.int64),
            t_s=table[:, 1].copy(),
            xy_m=table[:, 2:4].copy(),
            frame='pyshoe_nav',
            exist_and_correct=True,
            tile_edge_length_m=math.nan,
            source=str(path),
        )
    from scipy.io import loadmat

    content = loadmat(path)
    for key in ('GCP_meters', 'GCP_stride_numbers', 'GCP_exist_and_correct'):
        if key not in content:
            raise ValueError(f'{path.name} has no {key!r} (not a Koroglu GCP file?)')
    xy_m = np.asarray(content['GCP_meters'], dtype=np.float64)
    strides = np.asarray(content['GCP_stride_numbers']).ravel().astype(np.int64)
    if xy_m.ndim != 2 or xy_m.shape != (strides.size, 2):
        raise ValueError(f'{path.name}: GCP_meters {xy_m.shape} vs {strides.size} strides')
    imu_index = np.full(strides.size, -1, dtype=np.int64)
    t_s = np.full(strides.size, np.nan)
    stride_csv = _koroglu_stride_csv_for(path)
    if stride_csv.is_file():
        table = _read_stride_csv(stride_csv)
        if table.shape[0] <= strides.max():
            raise ValueError(
                f'{stride_csv.name} has {table.shape[0]} strides but {path.name} refers to '
                f'stride {strides.max()}'
            )
        imu_index = table[strides, 0].astype(np.int64)
        t_s = table[strides, 1].copy()
    tile = content.get('tile_edge_length')
    return GcpTruth(
        stride_number=strides,
        imu_index=imu_index,
        t_s=t_s,
        xy_m=xy_m,
        frame='gcp_mat',
        exist_and_correct=bool(np.asarray(content['GCP_exist_and_correct']).ravel()[0]),
        tile_edge_length_m=float(np.asarray(tile).ravel()[0]) if tile is not None else math.nan,
        source=str(path),
    )


@dataclass
class MocapTruth:
    """Optical motion-capture positions of one marker, m.

    Attributes:
        t_s: (M,) time, s, on the IMU clock (both start at sample 0; mocap at 100 Hz).
        position_m: (M, 3) marker position, m, in a right-handed z-up frame of the reference
            (gaitmap: x along the walkway; UMN: east, north, up);
            NaN where the marker was not seen.
        foot, marker: e.g. 'left', 'FCC' (heel).
    """

    t_s: np.ndarray
    position_m: np.ndarray
    foot: str
    marker: str
    rate_hz: float
    source: str = ''


GAITMAP_MOCAP_RATE_HZ = 100.0


def load_koroglu_running_gcp(path: str | Path) -> GcpTruth:
    """Foot-print truth of a Koroglu GDLBIO run (``SensorConnectData_N_GDLBIO.mat``).

    ``GCP_wcf`` (K x 2, m, the measured foot-prints, frame 'gcp_wcf') at the IMU samples
    ``strideIndex`` (0-based rows of ``imu_data``; t from ``timestamps``).
    """
    from scipy.io import loadmat

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f'ground-truth file not found: {path}')
    content = loadmat(path)
    for key in ('GCP_wcf', 'strideIndex', 'timestamps'):
        if key not in content:
            raise ValueError(f'{path.name} has no {key!r} (not a Koroglu GDLBIO file?)')
    xy_m = np.asarray(content['GCP_wcf'], dtype=np.float64)
    index = np.asarray(content['strideIndex']).ravel().astype(np.int64)
    t_all = np.asarray(content['timestamps'], dtype=np.float64).ravel()
    if xy_m.shape != (index.size, 2) or index.min() < 0 or index.max() >= t_all.size:
        raise ValueError(f'{path.name}: GCP_wcf {xy_m.shape} does not match strideIndex '
                         f'({index.size} strides, {t_all.size} samples)')
    return GcpTruth(stride_number=np.arange(index.size), imu_index=index, t_s=t_all[index],
                    xy_m=xy_m, frame='gcp_wcf', exist_and_correct=True,
                    tile_edge_length_m=math.nan, source=str(path))


def load_umn_mocap(path: str | Path, foot: str) -> MocapTruth:
    """UMN reference foot positions (``positionGt.csv``: time_index at 60 Hz, pos_left_x..z,
    pos_right_x..z in m, one row per IMU sample of ``imuMeas<Foot>.csv``).

    The file's frame is north-east-down: z is negative and falls further during every swing
    (the foot rises), and at the start the left foot is at -y of the right one while both
    walk towards +x (left of +x is -y only with z down). ``position_m`` is returned z up, as
    every `MocapTruth`: (file y, file x, -file z), i.e. east, north, up, so it relates to the
    ENU track by a proper rotation (compared as read, the tracks are mirror images)."""
    if foot not in ('left', 'right'):
        raise ValueError(f"foot must be 'left' or 'right', got {foot!r}")
    path = Path(path)
    names, data = _read_table(path, 1, ',')
    cols = [_resolve_column(f'pos_{foot}_{a}', names, data.shape[1], path) for a in 'xyz']
    index = data[:, _resolve_column('time_index', names, data.shape[1], path)]
    if not np.isfinite(index).all() or not (np.diff(index) > 0).all():
        raise ValueError(f'{path.name}: the time_index column must be finite and increasing')
    ned = data[:, cols]
    enu = np.column_stack([ned[:, 1], ned[:, 0], -ned[:, 2]])
    return MocapTruth(t_s=index / UMN_RATE_HZ, position_m=enu, foot=foot,
                      marker='foot', rate_hz=UMN_RATE_HZ, source=str(path))


def load_gaitmap_mocap(path: str | Path, foot: str, *, marker: str = 'FCC') -> MocapTruth:
    """Heel (``FCC``, or another marker) positions from gaitmap's ``mocap_sample.csv``.

    The file has a two-row header (``L_FCC``/``x``...), an index column in samples at 100 Hz
    and positions in mm; returned in m with t = index / 100 s.
    """
    if foot not in ('left', 'right'):
        raise ValueError(f"foot must be 'left' or 'right', got {foot!r}")
    path = Path(path)
    names, data = _read_table(path, 2, ',')
    prefix = {'left': 'L', 'right': 'R'}[foot]
    cols = [_resolve_column(f'{prefix}_{marker}/{a}', names, data.shape[1], path) for a in 'xyz']
    index = data[:, 0]
    if not np.isfinite(index).all() or not (np.diff(index) > 0).all():
        raise ValueError(f'{path.name}: the index column must be finite and increasing')
    return MocapTruth(
        t_s=index / GAITMAP_MOCAP_RATE_HZ,
        position_m=data[:, cols] * 1e-3,
        foot=foot,
        marker=marker,
        rate_hz=GAITMAP_MOCAP_RATE_HZ,
        source=str(path),
    )


# ---------------------------------------------------------------------------------------------
# Registry of the known recordings (paths relative to a data root the caller gives)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DatasetEntry:
    """One known recording, at ``relpath`` under a data root given by the caller.

    The root is the full collection (the bench's ``--data DIR``) or the repository's excerpts
    in ``test/data`` (same relative paths). ``truth`` is 'closed_loop' (start = end), 'mocap'
    (``truth_relpath`` -> load_gaitmap_mocap with the entry's foot), 'umn_mocap' (->
    load_umn_mocap with the entry's foot), 'gcp' (``truth_relpath`` -> load_koroglu_gcp),
    'gcp_wcf' (-> load_koroglu_running_gcp) or 'none'.
    """

    key: str
    relpath: str
    preset: str
    kwargs: Mapping = field(default_factory=lambda: MappingProxyType({}))
    truth: str = 'closed_loop'
    truth_relpath: str | None = None
    description: str = ''

    def path(self, root: str | Path) -> Path:
        """Path of the recording under the data root ``root``."""
        return Path(root) / self.relpath

    def truth_path(self, root: str | Path) -> Path | None:
        """Path of the ground-truth file under ``root``; None when the kind needs no file."""
        if self.truth_relpath is None:
            return None
        return Path(root) / self.truth_relpath

    def load(self, root: str | Path) -> ImuRecording:
        """Load the recording under ``root`` with its preset."""
        rec = load_preset(self.preset, self.path(root), **dict(self.kwargs))
        rec.notes['dataset_key'] = self.key
        return rec


def _entry(key, relpath, preset, truth, truth_relpath=None, description='', **kwargs):
    return DatasetEntry(key, relpath, preset, MappingProxyType(kwargs), truth, truth_relpath,
                        description)


DATASETS: tuple[DatasetEntry, ...] = (
    _entry('xio_short_walk', 'xio-gait-tracking/short_walk.csv', 'xio', 'closed_loop',
           description='x-io NGIMU, ~25 m closed loop, 41.6 s'),
    _entry('xio_long_walk', 'xio-gait-tracking/long_walk.csv', 'xio', 'closed_loop',
           description='x-io NGIMU, ~60 m closed loop, 70.7 s'),
    _entry('openshoe_figure8', 'openshoe-820hz/OpenShoeDataSet.txt', 'openshoe', 'closed_loop',
           description='OpenShoe 820 Hz, ~81 m figure-eight closed loop, 62.3 s'),
    *(
        _entry(f'gaitmap_walk_{foot}', 'gaitmap/imu_sample.csv', 'gaitmap', 'mocap',
               'gaitmap/mocap_sample.csv', f'NilsPod {foot} foot, 2 x 20 m walk, mocap heel',
               foot=foot)
        for foot in ('left', 'right')
    ),
    *(
        _entry(f'gaitmap_stair_{way}_{foot}', f'gaitmap/imu_sample_healthy_stair_{way}.csv',
               'gaitmap', 'none', None, f'NilsPod {foot} foot, one staircase {way}, no reference',
               foot=foot)
        for way in ('up', 'down')
        for foot in ('left', 'right')
    ),
    *(
        _entry(f'koroglu_{n}', f'koroglu-gcp/own/SensorConnectData_{n}.csv', 'koroglu', 'gcp',
               f'koroglu-gcp/own/SensorConnectData_{n}.mat',
               f'MicroStrain 3DM-GX5-25 200 Hz hallway walk {n}, per-stride footprints')
        for n in range(31, 37)
    ),
    *(
        _entry(f'koroglu_running_{n}', f'koroglu-running/SensorConnectData_{n}_GDLBIO.mat',
               'koroglu_running', 'gcp_wcf', f'koroglu-running/SensorConnectData_{n}_GDLBIO.mat',
               f'MicroStrain 3DM-GX5-25 200 Hz run/jog {n}, measured foot-prints')
        for n in (30, 51, 53, 56, 60, 66)
    ),
    *(
        _entry(f'umn_{foot}', f'umn-dual-foot-mocap/imuMeas{foot.capitalize()}.csv', 'umn',
               'umn_mocap', 'umn-dual-foot-mocap/positionGt.csv',
               f'UMN {foot} foot, 60 Hz, 120 s walk with turns, foot-position reference',
               foot=foot)
        for foot in ('left', 'right')
    ),
)
