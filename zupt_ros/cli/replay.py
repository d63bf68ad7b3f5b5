"""Offline replay of an IMU bag through the `Navigator`: trajectory CSV, summary, output bag.

`replay_bag` streams one ``sensor_msgs/msg/Imu`` topic of a bag (ROS 2 mcap / sqlite3, ROS 1
``.bag``; read through `bagio`) in chunks through `Navigator.run` (which continues from its state,
so chunked == batch and memory stays bounded), and writes into an existing directory. Messages
are taken in recorded order (bag time, what a live node would have received), none dropped or
reordered before the input gate, which decides as in the node (stamps, frame id, values, time
jumps). A bag with no usable sample, with no plausible rate, or whose every accepted sample is
at the sensor's full scale is refused (`bagio.BagError`). Output:

- ``trajectory.csv``: one row per IMU sample (`TRAJECTORY_COLUMNS`). ``t`` is the header stamp in
  s, printed exactly from the integer nanoseconds. Position (m), velocity (m/s), orientation
  (quaternion x, y, z, w of the sensor frame in the world frame) and the position covariance
  (m^2, upper triangle) are in the ENU world frame (REP-103: x east, y north, z up), origin at
  the sensor's position at alignment. sigma_par / sigma_perp (m) are the filter's position sigma
  along / across the walking direction; the ``_analytic`` columns are the path-aware bound
  (`zupt_ros.core.path_bound`: eqs. (11) and (12) of Wang et al. 2018 generalised to the walked
  path) from the online gait estimate (nan before alignment / before the gait is known). The
  covariance is the filter's own (NED inside, rotated to ENU here). ``ratio_par`` /
  ``ratio_perp`` (filter sigma / bound) and ``monitor_level`` (0 OK, 1 WARN, 2 ERROR) are what
  `zupt_ros.core.monitor` (zupt_monitor's core, default thresholds) makes of each sample.
- ``output_bag/``: a ROS 2 bag (mcap) of the node's output topics (`OUTPUT_TOPICS`: pose,
  odometry, analytic pose, walking direction, stance; not ~/path, whose every message repeats
  the footfalls so far)
  holding the messages zupt_node publishes for the same input: the node's input gate
  (`zupt_ros.core.input_gate`: stamps, frame id, values) and its output policy
  (`zupt_ros.ros.output_policy`: what is published when, and what each message holds, in ENU),
  CDR-encoded by `zupt_ros.io.cdr`. Header stamps and bag times are the stamps of the IMU
  samples that produced them.
- ``summary.json`` (see `replay_bag`), and ``report.png`` (`zupt_ros.io.report`).

The navigator's time is the node's: seconds since the first valid stamp, from integer ns. The
NED -> ENU conversions are `zupt_ros.ros.frames`, applied to whole chunks. No rclpy, no rosbags
import here: `bagio` does the bag I/O.
"""

from __future__ import annotations

import json
import math
import queue
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from zupt_ros.core import kernel
from zupt_ros.core.config import NavConfig
from zupt_ros.core.input_gate import CLIP_KEYS, short_steps
from zupt_ros.core.monitor import CovarianceMonitor, monitor_columns
from zupt_ros.core.pipeline import Navigator, RateUnknownError
from zupt_ros.io import bagio, cdr
from zupt_ros.ros import frames
from zupt_ros.ros.output_policy import PublicationSchedule, child_frame_id, navigation_records

__all__ = [
    "DEFAULT_CHUNK_SAMPLES",
    "OUTPUT_BAG_NAME",
    "OUTPUT_TOPICS",
    "SUMMARY_KEYS",
    "TRAJECTORY_COLUMNS",
    "ReplayResult",
    "exact_predictor_curve",
    "format_csv_rows",
    "replay_bag",
]

TRAJECTORY_COLUMNS = (
    "t", "x", "y", "z", "qx", "qy", "qz", "qw", "vx", "vy", "vz", "stance", "sigma_par",
    "sigma_perp", "sigma_par_analytic", "sigma_perp_analytic", "cov_xx", "cov_xy", "cov_xz",
    "cov_yy", "cov_yz", "cov_zz", "ratio_par", "ratio_perp", "monitor_level",
)
#: Decimals printed per CSV column group: position 1 um, quaternion 1e-9, velocity 1 um/s,
#: sigma 1 nm, covariance 1e-12 m^2, ratio 1e-6.
_DECIMALS = {"position": 6, "quaternion": 9, "velocity": 6, "sigma": 9, "covariance": 12,
             "ratio": 6}

POSE_MSGTYPE = "geometry_msgs/msg/PoseWithCovarianceStamped"
ODOM_MSGTYPE = "nav_msgs/msg/Odometry"
BOOL_MSGTYPE = "std_msgs/msg/Bool"
VECTOR_MSGTYPE = "geometry_msgs/msg/Vector3Stamped"
OUTPUT_TOPICS = {
    "/zupt_node/pose": POSE_MSGTYPE,
    "/zupt_node/odom": ODOM_MSGTYPE,
    "/zupt_node/analytic_pose": POSE_MSGTYPE,
    "/zupt_node/walking_direction": VECTOR_MSGTYPE,
    "/zupt_node/stance": BOOL_MSGTYPE,
}
OUTPUT_BAG_NAME = "output_bag"
DEFAULT_CHUNK_SAMPLES = 8192
#: Keys every summary.json holds.
SUMMARY_KEYS = (
    "bag", "topic", "frame_id", "samples", "duration_s", "rate_hz", "aligned", "aligned_at_s",
    "strides", "distance_m", "stance_fraction", "gait", "final_position_m", "final_sigma_m",
    "final_sigma_ratio_filter_to_analytic", "loop_closure_m", "samples_per_s", "wall_time_s",
    "timings_s", "rejections", "clipped", "saturated_samples", "time_jumps", "time_jump_resets",
    "interleaving_detections", "short_step_fraction", "gaps", "realignments",
    "alignment_refusals", "tilt_rejections", "publish_rate_hz",
    "output_messages", "exact_predictor", "walk_start_s", "frame", "config", "monitor",
    "kernel",
)

_NS_PER_S = 1_000_000_000


# ---------------------------------------------------------------------------------------------
# Fast CSV rows (numpy, fixed-point decimal)
# ---------------------------------------------------------------------------------------------


#: ASCII of 0000 .. 9999 as one uint32 each (the bytes of 4 decimal digits).
_QUADS = np.frombuffer("".join(f"{i:04d}" for i in range(10000)).encode(), np.uint32)


def _padded_digits(values, width: int) -> np.ndarray:
    """(N, width) uint8: the ASCII digits of ``values`` (int64 >= 0, < 10**width), zero
    padded, four at a time. Up to 15 digits in float64 (integers below 2**53: each quotient
    floor(x / 10**4) and remainder exact, and several times faster than int64 division)."""
    n = values.shape[0]
    groups = (width + 3) // 4
    quads = np.empty((n, groups), dtype=np.uint32)
    q = values.astype(np.float64) if width <= 15 else values
    for g in range(groups - 1, -1, -1):
        r = q
        q = np.floor(r / 10000.0) if width <= 15 else r // 10000
        quads[:, g] = _QUADS[(r - q * 10000).astype(np.intp)]
    return quads.view(np.uint8)[:, 4 * groups - width:]


def _digits_field(int_part, frac_part, negative, decimals: int) -> np.ndarray:
    """(N, W) uint8: optional '-', the integer digits, '.', ``decimals`` fraction digits; unused
    leading cells are 0 (dropped when the rows are joined)."""
    n = int_part.shape[0]
    n_digits = np.ones(n, dtype=np.int64)
    top = int(int_part.max()) if n else 0
    for k in range(1, 19):
        if top < 10**k:
            break
        n_digits += int_part >= 10**k
    width_int = int(n_digits.max()) if n else 1
    out = np.zeros((n, 1 + width_int + (1 + decimals if decimals else 0)), dtype=np.uint8)
    out[:, 0] = np.where(negative, 45, 0)
    digits = _padded_digits(int_part, width_int)
    if width_int > 1:  # no leading zeros
        lead = np.arange(width_int) < (width_int - n_digits)[:, None]
        digits = np.where(lead, np.uint8(0), digits)
    out[:, 1:1 + width_int] = digits
    if decimals:
        out[:, 1 + width_int] = 46
        out[:, 2 + width_int:] = _padded_digits(frac_part, decimals)
    return out


def _python_field(values: np.ndarray, decimals: int) -> np.ndarray:
    """Slow path (values too large for int64 fixed point): Python formatting, NUL padded; no
    sign on a value printed as zero (as the fast path)."""
    text = [f"{v:.{decimals}f}" for v in values.tolist()]
    text = [x[1:] if x[0] == "-" and not x.strip("-0.") else x for x in text]
    return np.array(text, dtype="S").view(np.uint8).reshape(len(text), -1)


def _fixed_field(values: np.ndarray, decimals: int) -> np.ndarray:
    """Floats as fixed-point decimal text (like ``'%.{decimals}f'``; nan / inf / -inf)."""
    v = np.asarray(values, dtype=np.float64)
    finite = np.isfinite(v)
    scale = 10**decimals
    mag = np.where(finite, np.abs(v), 0.0)
    if mag.size and mag.max() * scale >= 9.0e18:
        return _python_field(v, decimals)
    m = np.rint(mag * scale).astype(np.int64)
    whole = m // scale
    out = _digits_field(whole, m - whole * scale, finite & (v < 0) & (m > 0), decimals)
    if not finite.all():
        if out.shape[1] < 4:
            out = np.concatenate([np.zeros((out.shape[0], 4 - out.shape[1]), np.uint8), out],
                                 axis=1)
        for word, mask in ((b"nan", np.isnan(v)), (b"inf", np.isposinf(v)),
                           (b"-inf", np.isneginf(v))):
            if mask.any():
                out[mask] = 0
                out[np.ix_(np.flatnonzero(mask), np.arange(len(word)))] = np.frombuffer(
                    word, np.uint8)
    return out


def _stamp_field(stamps_ns: np.ndarray) -> np.ndarray:
    """Integer ns stamps as exact decimal seconds with 9 decimals."""
    s = np.asarray(stamps_ns, dtype=np.int64)
    mag = np.abs(s)
    whole = mag // _NS_PER_S
    return _digits_field(whole, mag - whole * _NS_PER_S, s < 0, 9)


def format_csv_rows(fields) -> bytes:
    """Join (N, W_i) uint8 fields (from `_fixed_field` / `_stamp_field`) into CSV rows."""
    fields = list(fields)
    n = fields[0].shape[0]
    comma = np.full((n, 1), 44, np.uint8)
    parts = []
    for f in fields:
        parts += [f, comma]
    parts[-1] = np.full((n, 1), 10, np.uint8)
    block = np.concatenate(parts, axis=1).ravel()
    return block[block != 0].tobytes()


def _trajectory_rows(stamps_ns, pos_enu, q_xyzw, vel_enu, stance, sigmas, cov_enu,
                     monitor) -> bytes:
    d = _DECIMALS
    fields = [_stamp_field(stamps_ns)]
    fields += [_fixed_field(pos_enu[:, i], d["position"]) for i in range(3)]
    fields += [_fixed_field(q_xyzw[:, i], d["quaternion"]) for i in range(4)]
    fields += [_fixed_field(vel_enu[:, i], d["velocity"]) for i in range(3)]
    fields.append(_fixed_field(stance.astype(np.float64), 0))
    fields += [_fixed_field(s, d["sigma"]) for s in sigmas]
    for i, j in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)):
        fields.append(_fixed_field(cov_enu[:, i, j], d["covariance"]))
    ratio_par, ratio_perp, level = monitor
    fields += [_fixed_field(ratio_par, d["ratio"]), _fixed_field(ratio_perp, d["ratio"]),
               _fixed_field(level.astype(np.float64), 0)]
    return format_csv_rows(fields)


# ---------------------------------------------------------------------------------------------
# Exact predictor (zupt_ros.core.analytic), if available
# ---------------------------------------------------------------------------------------------


def exact_predictor_curve(cfg: NavConfig, gait: dict, rate_hz: float, duration_s: float,
                          lead_in_rest_s: float = 0.0):
    """Position sigmas (along, across) of `analytic.ExactPredictor` for ``lead_in_rest_s`` s of
    rest (ZUPTs) followed by a straight walk with the estimated gait (stride period, stance,
    stride length), at the recording's rate with the config's IMU noise and ZUPT sigma, over
    ``duration_s`` s from alignment in all. The real walk turns; the predictor's walk does not.

    Returns ((t_s, sigma_par_m, sigma_perp_m) or None, status string).
    """
    try:
        from zupt_ros.core.analytic import ExactPredictor
        from zupt_ros.core.sim import GaitSpec
    except ImportError as err:  # pragma: no cover - analytic.py is part of the package
        return None, f"exact predictor not available ({err})"
    values = [gait.get(k) for k in ("stride_period_s", "stance_s", "stride_length_m")]
    if not all(v is not None and math.isfinite(v) for v in values):
        return None, "gait not estimated (no complete stride)"
    if not (duration_s > 0 and math.isfinite(rate_hz)):
        return None, "no navigation time"
    spec = GaitSpec(stride_period_s=values[0], stance_s=values[1], stride_length_m=values[2])
    lead_in = min(max(float(lead_in_rest_s), 0.0), 0.9 * duration_s)
    try:
        pred = ExactPredictor.from_gait(spec, rate_hz, cfg.imu.arw_rad_per_sqrt_s,
                                        cfg.imu.vrw_m_s_per_sqrt_s, cfg.zupt.sigma_mps)
        out = pred.predict(duration_s - lead_in, lead_in_rest_s=lead_in,
                           initial_heading_sigma_rad=math.radians(
                               cfg.alignment.initial_heading_sigma_deg))
    except (ValueError, FloatingPointError) as err:
        return None, f"exact predictor failed: {err}"
    return (out.t_s, out.sigma_parallel_m, out.sigma_perpendicular_m), "ok"


# ---------------------------------------------------------------------------------------------
# The replay
# ---------------------------------------------------------------------------------------------


@dataclass
class ReplayResult:
    """What `replay_bag` produced. ``arrays`` (per sample, NED, SI) only with keep_arrays."""

    summary: dict
    out_dir: Path
    arrays: dict | None = None
    report_data: dict = field(default_factory=dict)


def _finite_or_none(x):
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _clean_json(obj):
    """NaN / inf -> None (strict JSON), numpy scalars -> Python."""
    if isinstance(obj, dict):
        return {str(k): _clean_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean_json(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return _finite_or_none(obj)
    return obj


class _Chunks:
    """Chunks of (stamps_ns, stamp s, gyro, accel, frame ids) arrays of about ``chunk_samples``
    rows from a bagio Imu stream's decoded blocks."""

    def __init__(self, stream, chunk_samples: int):
        self.stream = stream
        self.chunk = int(chunk_samples)

    def __iter__(self):
        parts, rows = [], 0
        for block in self.stream.iter_blocks():
            parts.append(block)
            rows += block[0].size
            while rows >= self.chunk:
                joined = [np.concatenate(col) for col in zip(*parts, strict=True)]
                yield tuple(col[:self.chunk] for col in joined)
                rest = tuple(col[self.chunk:] for col in joined)
                parts, rows = ([rest], rest[0].size) if rest[0].size else ([], 0)
        if parts:
            yield tuple(np.concatenate(col) for col in zip(*parts, strict=True))


class _Prefetched:
    """The items of ``iterable`` made in a thread, at most ``depth`` ahead: decoding the bag
    (zstd and numpy release the GIL) overlaps the filter. The producer's error is raised where
    its item would have come; `close` (also when the iteration ends or is abandoned) stops the
    producer, which closes ``iterable``'s iterator in its own thread."""

    def __init__(self, iterable, depth: int = 2):
        self._source = iterable
        self._queue = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._thread = None

    def __iter__(self):
        self._thread = threading.Thread(target=self._produce, name="zupt_replay_decode",
                                        daemon=True)
        self._thread.start()
        try:
            while True:
                kind, item = self._queue.get()
                if kind == "error":
                    raise item
                if kind == "end":
                    return
                yield item
        finally:
            self.close()

    def _produce(self) -> None:
        it = iter(self._source)
        try:
            for item in it:
                if not self._put(("item", item)):
                    return
            self._put(("end", None))
        except BaseException as err:  # raised in the consumer
            self._put(("error", err))
        finally:
            close = getattr(it, "close", None)
            if close is not None:
                close()

    def _put(self, entry) -> bool:
        while not self._stop.is_set():
            try:
                self._queue.put(entry, timeout=0.05)
                return True
            except queue.Full:
                continue
        return False

    def close(self) -> None:
        """Stop the producer and wait for it (idempotent)."""
        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None and thread is not threading.current_thread():
            thread.join()


def replay_bag(bag, out_dir, cfg: NavConfig | None = None, *, topic: str | None = None,
               publish_rate_hz: float | None = None,
               chunk_samples: int = DEFAULT_CHUNK_SAMPLES, progress=None,
               write_report: bool = True, exact_predictor: bool = True,
               keep_arrays: bool = False, expected_messages: int | None = None) -> ReplayResult:
    """Replay one Imu topic of ``bag`` into the existing directory ``out_dir``.

    ``topic=None`` takes the bag's only Imu topic. ``progress(n_samples_done)`` is called after
    every chunk. Raises `bagio.BagError` for an unreadable bag or topic (possibly mid-way, for a
    corrupt chunk), OSError when the output cannot be written. ``expected_messages`` (the count
    in the bag's index): a bag yielding fewer or more messages is corrupt (BagError); the mcap
    reader can skip a damaged record silently, this catches it.

    summary.json (also returned as ``.summary``): samples, duration_s, rate_hz, strides,
    distance_m (sum of stride lengths), stance_fraction, gait (stride_period_s, stance_s,
    stride_length_m, mean_speed_mps), final_position_m (ENU), final_sigma_m (filter and
    analytic, and the exact predictor's when available), loop_closure_m (end - start:
    horizontal, 3-D, and in % of distance), samples_per_s (wall-clock throughput), timings_s
    (decode / filter / write / report), rejections (per reason of the input gate, the node's
    rules), clipped (accepted samples at full scale, per axis) and more (`SUMMARY_KEYS`).
    """
    wall0 = time.perf_counter()
    # report.png is drawn in a child process started now: importing matplotlib overlaps the
    # filter (`report.ReportProcess`; the same report, drawn here if the child cannot run)
    reporter = None
    if write_report:
        from zupt_ros.io.report import ReportProcess

        reporter = ReportProcess()
    try:
        return _replay(bag, out_dir, cfg, topic=topic, publish_rate_hz=publish_rate_hz,
                       chunk_samples=chunk_samples, progress=progress,
                       write_report=write_report, exact_predictor=exact_predictor,
                       keep_arrays=keep_arrays, expected_messages=expected_messages,
                       wall0=wall0, reporter=reporter)
    finally:
        if reporter is not None:
            reporter.close()


def _replay(bag, out_dir, cfg, *, topic, publish_rate_hz, chunk_samples, progress,
            write_report, exact_predictor, keep_arrays, expected_messages, wall0,
            reporter) -> ReplayResult:
    """`replay_bag` (``wall0``: its start, perf_counter s; ``reporter``: a
    `report.ReportProcess` or None)."""
    cfg = cfg or NavConfig()
    out_dir = Path(out_dir)
    if not out_dir.is_dir():
        raise OSError(f"output directory does not exist: {out_dir}")
    rate_pub = float(publish_rate_hz or cfg.node.publish_rate_hz)
    if not (rate_pub > 0 and math.isfinite(rate_pub)):
        raise ValueError(f"publish rate must be positive, got {publish_rate_hz!r}")
    stream = bagio.iter_imu_messages(bag, topic, with_stamp_ns=True, recorded_order=True)
    chunks = _Prefetched(_Chunks(stream, chunk_samples))  # decoded in a thread
    nav = Navigator(cfg)
    schedule = PublicationSchedule(rate_pub, cfg.node.publish_on_stance)
    world = cfg.node.world_frame
    counts = dict.fromkeys(OUTPUT_TOPICS, 0)
    timings = {"decode": 0.0, "filter": 0.0, "write": 0.0, "report": 0.0}
    kept = []  # decimated samples for the report
    kept_stance = []  # (t_s, stance) at each ~/stance output, for the report's timeline
    full = [] if keep_arrays else None
    n_done = 0
    duration_s = 0.0  # over accepted samples: the sum of their steps, less the time jumps
    prev_accepted_ns = None
    short_steps_n = [0, 0]  # accepted steps below half a period, positive steps (bunching)
    last_stamp = None
    aligned_at_s = walk_start_s = None
    last = {}
    monitor = CovarianceMonitor()
    levels_seen = np.zeros(3, dtype=np.int64)  # aligned samples with a bound, per level
    worst = {"par": [math.inf, -math.inf], "perp": [math.inf, -math.inf]}  # ratio min, max

    csv_path = out_dir / "trajectory.csv"
    writer = bagio.BagWriter(out_dir / OUTPUT_BAG_NAME, storage="mcap")
    with open(csv_path, "wb", buffering=1 << 20) as csv_file:
        csv_file.write((",".join(TRAJECTORY_COLUMNS) + "\n").encode())
        writer.open()
        csv_rows = _CsvRows(csv_file, monitor, levels_seen, worst)
        try:
            for name, msgtype in OUTPUT_TOPICS.items():
                writer.add_topic(name, msgtype)
            tick = time.perf_counter()
            for stamps, t, gyro, accel, frame_ids in chunks:
                t1 = time.perf_counter()
                timings["decode"] += t1 - tick
                codes, t_nav = nav.gate.check_headers(stamps, frame_ids)
                child = child_frame_id(cfg.frames.body, nav.gate.frame_id)
                try:
                    res = nav.run(t_nav, gyro, accel, keep_full_covariance=True,
                                  header_codes=codes)
                except RateUnknownError as err:
                    raise bagio.BagError(f"{bag}: {stream.topic}: {err}") from None
                jumps = list(nav.gate.jump_rows)
                acc_idx = np.flatnonzero(res.accepted)
                if acc_idx.size:
                    acc_ns = stamps[acc_idx]
                    steps = np.diff(acc_ns, prepend=acc_ns[0] if prev_accepted_ns is None
                                    else prev_accepted_ns)
                    steps[np.isin(acc_idx, [k for k, _ in jumps])] = 0
                    duration_s += float(steps.sum()) / 1e9
                    short, total = short_steps(steps / 1e9, nav.sample_rate_hz)
                    short_steps_n[0] += short
                    short_steps_n[1] += total
                    prev_accepted_ns = int(acc_ns[-1])
                    last_stamp = prev_accepted_ns
                t2 = time.perf_counter()
                timings["filter"] += t2 - t1
                direction = res.walking_direction_ne
                pos_enu = frames.ned_to_enu_vector(res.position)
                vel_enu = frames.ned_to_enu_vector(res.velocity)
                q_enu = frames.attitude_wxyz_to_enu_quaternion_xyzw(res.attitude)
                cov_enu = frames.ned_to_enu_covariance(res.position_covariance)
                sigmas = (res.sigma_par, res.sigma_perp, res.sigma_par_analytic,
                          res.sigma_perp_analytic)
                csv_rows.put(stamps, pos_enu, q_enu, vel_enu, res.stance, sigmas, cov_enu)
                stance_idx, nav_idx = _select(schedule, stamps, res, jumps)
                gyro_var = cfg.imu.arw_rad_per_sqrt_s**2 * nav.sample_rate_hz  # per sample
                _publish(writer, counts, stance_idx, nav_idx, stamps, res, gyro, gyro_var,
                         world, child)
                if nav_idx.size:
                    kept.append({"t_s": t[nav_idx], "aligned": res.aligned[nav_idx],
                                 "position_enu": pos_enu[nav_idx],
                                 "covariance_en": cov_enu[nav_idx][:, 0:2, 0:2],
                                 "sigma_up_m": np.sqrt(np.maximum(cov_enu[nav_idx][:, 2, 2],
                                                                  0.0)),
                                 "sigmas": np.stack([s[nav_idx] for s in sigmas], axis=1)})
                if stance_idx.size:  # every change of the flag is in it
                    kept_stance.append((t[stance_idx], res.stance[stance_idx]))
                if aligned_at_s is None and res.aligned.any():
                    aligned_at_s = float(t[int(np.argmax(res.aligned))])
                if walk_start_s is None:
                    moving = res.aligned & res.accepted & ~res.stance
                    if moving.any():
                        walk_start_s = float(t[int(np.argmax(moving))])
                last = {"position_enu": pos_enu[-1], "sigmas": [float(s[-1]) for s in sigmas],
                        "aligned": bool(res.aligned[-1])}
                if full is not None:
                    full.append({"t_s": t, "stamp_ns": stamps, "position": res.position,
                                 "velocity": res.velocity, "attitude": res.attitude,
                                 "position_covariance": res.position_covariance,
                                 "stance": res.stance, "aligned": res.aligned,
                                 "accepted": res.accepted, "sigma_par": res.sigma_par,
                                 "sigma_perp": res.sigma_perp,
                                 "sigma_par_analytic": res.sigma_par_analytic,
                                 "sigma_perp_analytic": res.sigma_perp_analytic,
                                 "direction_ne": direction})
                n_done += t.shape[0]
                tick = time.perf_counter()
                timings["write"] += tick - t2
                if progress is not None:
                    progress(n_done)
            tick = time.perf_counter()
            csv_rows.close()
            timings["write"] += time.perf_counter() - tick
        finally:
            chunks.close()
            csv_rows.stop()
            writer.close()
    if n_done == 0:  # pragma: no cover - bagio refuses a topic without messages
        raise bagio.BagError(f"no Imu messages in {bag}")
    if expected_messages is not None and n_done != expected_messages:
        raise bagio.BagError(f"bag {bag} is corrupt: its index lists {expected_messages} "
                             f"messages on {stream.topic}, {n_done} could be read")
    _refuse_unusable(bag, stream.topic, nav.gate, n_done)

    gait = nav.gait
    gait_values = {"stride_period_s": gait.stride_period_s, "stance_s": gait.stance_s,
                   "stride_length_m": gait.stride_length_m, "mean_speed_mps": gait.mean_speed_mps}
    report_data = {k: np.concatenate([c[k] for c in kept]) for k in kept[0]} if kept else {}
    if report_data and kept_stance:
        report_data["stance_t_s"] = np.concatenate([c[0] for c in kept_stance])
        report_data["stance"] = np.concatenate([c[1] for c in kept_stance])
    exact, exact_status = None, "disabled"
    t_rep = time.perf_counter()
    if exact_predictor:
        nav_time = (last_stamp / 1e9 - aligned_at_s) if aligned_at_s is not None else 0.0
        lead_in = (walk_start_s - aligned_at_s) if walk_start_s is not None else 0.0
        exact, exact_status = exact_predictor_curve(cfg, gait_values, nav.rate_hz, nav_time,
                                                    lead_in_rest_s=lead_in)
        if exact is not None:
            report_data["exact"] = (exact[0] + aligned_at_s, exact[1], exact[2])
    summary = _summary(bag, stream, cfg, nav, n_done, duration_s, aligned_at_s,
                       walk_start_s, gait_values, last, exact, exact_status, counts, rate_pub)
    summary["monitor"] = _monitor_summary(monitor, levels_seen, worst)
    # Steps below half a period (`input_gate.short_step_fraction`): stamps taken on delivery.
    summary["short_step_fraction"] = (short_steps_n[0] / short_steps_n[1]
                                      if short_steps_n[1] else None)
    if write_report and report_data:
        reporter.draw(out_dir / "report.png", report_data, title=_report_title(bag, summary))
    timings["report"] = time.perf_counter() - t_rep
    wall = time.perf_counter() - wall0
    summary["wall_time_s"] = wall
    summary["samples_per_s"] = n_done / wall if wall > 0 else None
    summary["timings_s"] = timings
    summary = _clean_json(summary)
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    arrays = None
    if full is not None:
        arrays = {k: np.concatenate([c[k] for c in full]) for k in full[0]}
    return ReplayResult(summary=summary, out_dir=out_dir, arrays=arrays, report_data=report_data)


class _CsvRows:
    """trajectory.csv rows of each chunk, the monitor columns included, formatted and written
    in a thread, in order: the numpy formatting (like the C kernel) releases the GIL, so the
    CSV of one chunk is made on the second core while the next one is filtered. The monitor
    state, ``levels_seen`` and ``worst`` are the thread's until `close`. An error of the thread
    (an unwritable file) is raised in the caller at the next `put` or at `close`."""

    def __init__(self, csv_file, monitor, levels_seen, worst):
        self._file, self._monitor = csv_file, monitor
        self._levels_seen, self._worst = levels_seen, worst
        self._queue = queue.Queue(maxsize=2)  # chunks in flight: memory stays bounded
        self._error = None
        self._thread = threading.Thread(target=self._loop, name="zupt_replay_csv", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        while (chunk := self._queue.get()) is not None:
            if self._error is not None:
                continue  # failed: drain until stopped
            try:
                stamps, pos_enu, q_enu, vel_enu, stance, sigmas, cov_enu = chunk
                mon = monitor_columns(stamps, *sigmas, monitor=self._monitor)
                _note_monitor(mon, self._levels_seen, self._worst)
                self._file.write(_trajectory_rows(stamps, pos_enu, q_enu, vel_enu, stance,
                                                  sigmas, cov_enu, mon))
            except BaseException as err:  # re-raised in the caller
                self._error = err

    def _raise(self) -> None:
        if self._error is not None:
            raise self._error

    def put(self, *chunk) -> None:
        """Queue one chunk's rows (waits while two are in flight)."""
        self._raise()
        self._queue.put(chunk)

    def close(self) -> None:
        """Wait until every queued chunk is written; raise the thread's error, if any."""
        self.stop()
        self._raise()

    def stop(self) -> None:
        """End the thread after the queued chunks (idempotent; raises nothing)."""
        if self._thread.is_alive():
            self._queue.put(None)
            self._thread.join()


def _refuse_unusable(bag, topic, gate, n_messages) -> None:
    """BagError (one line) for a bag nothing can be navigated from: every message rejected by
    the input gate, or every accepted sample at the sensor's full scale."""
    if gate.accepted == 0:
        reasons = ", ".join(f"{k} {v}" for k, v in gate.rejections.items() if v)
        raise bagio.BagError(f"{bag}: no usable IMU message on {topic}: all {n_messages} "
                             f"rejected by the input rules ({reasons})")
    if gate.saturated == gate.accepted:
        raise bagio.BagError(f"{bag}: every accepted IMU message on {topic} ({gate.accepted}) "
                             "is at the sensor's full scale (imu.gyro_range_rad_s / "
                             "imu.accel_range_m_s2): wrong units or range?")


def _select(schedule, stamps, res, jumps):
    """`PublicationSchedule.select` over one chunk, the schedule restarting (as the node's does)
    at a backward time jump, where the navigation restarts."""
    edges = [0, *[k for k, way in jumps if way == "back"], len(stamps)]
    stance_parts, nav_parts = [], []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        if a > 0:
            schedule.reset()
        st, nv, _ = schedule.select(stamps[a:b], res.accepted[a:b], res.stance[a:b],
                                    res.aligned[a:b])
        stance_parts.append(st + a)
        nav_parts.append(nv + a)
    return np.concatenate(stance_parts), np.concatenate(nav_parts)


def _note_monitor(mon, levels_seen, worst) -> None:
    """Accumulate the monitor's per-level sample counts and ratio extremes of one chunk."""
    rp, rq, level = mon
    known = np.isfinite(rp) & np.isfinite(rq)
    if known.any():
        levels_seen += np.bincount(level[known], minlength=3)[:3]
        for key, r in (("par", rp[known]), ("perp", rq[known])):
            worst[key][0] = min(worst[key][0], float(r.min()))
            worst[key][1] = max(worst[key][1], float(r.max()))


def _monitor_summary(monitor, levels_seen, worst) -> dict:
    """summary.json "monitor": fraction of the samples with a bound at each level, ratio range,
    final ratios and level (`zupt_ros.core.monitor`, default thresholds)."""
    n = int(levels_seen.sum())
    last = monitor.last or {}
    return {
        "samples_with_bound": n,
        "fraction_ok": levels_seen[0] / n if n else None,
        "fraction_warn": levels_seen[1] / n if n else None,
        "fraction_error": levels_seen[2] / n if n else None,
        "ratio_par_range": worst["par"] if n else None,
        "ratio_perp_range": worst["perp"] if n else None,
        "final_level": int(monitor.level),
        "warn_ratio": monitor.config.warn_ratio,
        "error_ratio": monitor.config.error_ratio,
        "min_duration_s": monitor.config.min_duration_s,
        "final_ratio_par": last.get("ratio_parallel"),
        "final_ratio_perp": last.get("ratio_perpendicular"),
    }


def _publish(writer, counts, stance_idx, nav_idx, stamps, res, gyro, gyro_var, world,
             child):
    """Write the output topics for the selected samples of one chunk (`PublicationSchedule`),
    with the records of `navigation_records` (what the node publishes)."""
    if stance_idx.size:
        raws = cdr.encode_bool_cdr(res.stance[stance_idx].tolist())
        writer.write_serialized_many(
            ("/zupt_node/stance", BOOL_MSGTYPE, raw, stamp)
            for raw, stamp in zip(raws, stamps[stance_idx].tolist(), strict=True))
        counts["/zupt_node/stance"] += stance_idx.size
    sel = nav_idx
    if sel.size == 0:
        return
    rec = navigation_records(
        stamps[sel], res.position[sel], res.attitude[sel], res.velocity[sel],
        res.covariance[sel], gyro[sel], res.gyro_bias[sel], res.sigma_par_analytic[sel],
        res.sigma_perp_analytic[sel], res.walking_direction_ne[sel], gyro_var)
    poses = cdr.encode_pose_with_covariance_cdr(rec.stamp_ns, world, rec.position_m,
                                                rec.orientation_xyzw, rec.pose_covariance)
    odoms = cdr.encode_odometry_cdr(rec.stamp_ns, world, child, rec.position_m,
                                    rec.orientation_xyzw, rec.pose_covariance,
                                    rec.linear_velocity_m_s, rec.angular_velocity_rad_s,
                                    rec.twist_covariance)
    directions = cdr.encode_vector3_stamped_cdr(rec.stamp_ns, world, rec.walking_direction)
    known = rec.has_analytic
    analytic = iter(cdr.encode_pose_with_covariance_cdr(
        rec.stamp_ns[known], world, rec.position_m[known], rec.orientation_xyzw[known],
        rec.analytic_covariance[known]) if known.any() else ())
    # per stamp in the node's order (output_policy.NAVIGATION_ORDER): the pose last
    items = []
    for raw_dir, has_bound, raw_odom, raw_pose, stamp in zip(
            directions, known.tolist(), odoms, poses, rec.stamp_ns.tolist(), strict=True):
        items.append(("/zupt_node/walking_direction", VECTOR_MSGTYPE, raw_dir, stamp))
        if has_bound:
            items.append(("/zupt_node/analytic_pose", POSE_MSGTYPE, next(analytic), stamp))
        items.append(("/zupt_node/odom", ODOM_MSGTYPE, raw_odom, stamp))
        items.append(("/zupt_node/pose", POSE_MSGTYPE, raw_pose, stamp))
    writer.write_serialized_many(items)
    counts["/zupt_node/pose"] += sel.size
    counts["/zupt_node/odom"] += sel.size
    counts["/zupt_node/walking_direction"] += sel.size
    counts["/zupt_node/analytic_pose"] += int(known.sum())


def _ratio(a, b):
    a, b = _finite_or_none(a), _finite_or_none(b)
    return a / b if a is not None and b else None


def _summary(bag, stream, cfg, nav, n_done, duration_s, aligned_at_s, walk_start_s,
             gait_values, last, exact, exact_status, counts, rate_pub) -> dict:
    gait = nav.gait
    end = np.asarray(last.get("position_enu", np.full(3, np.nan)), dtype=float)
    aligned = aligned_at_s is not None
    # The start is the origin (the sensor at alignment); before alignment nothing moved.
    horizontal = float(np.hypot(end[0], end[1])) if aligned else None
    three_d = float(np.linalg.norm(end)) if aligned else None
    distance = gait.distance_m
    s = last.get("sigmas", [math.nan] * 4)
    final_sigma = {"filter": {"par": s[0], "perp": s[1]},
                   "analytic": {"par": s[2], "perp": s[3]},
                   "exact_predictor": None}
    if exact is not None:
        final_sigma["exact_predictor"] = {"par": float(exact[1][-1]), "perp": float(exact[2][-1])}
    return {
        "tool": "zupt_replay",
        "kernel": kernel.BACKEND,  # the filter loop used (`zupt_ros.core.kernel`): c or python
        "bag": str(bag),
        "topic": stream.topic,
        "frame_id": nav.gate.frame_id,
        "samples": n_done,
        "duration_s": duration_s,
        "rate_hz": nav.rate_hz,
        "aligned": aligned,
        "aligned_at_s": aligned_at_s,
        "strides": gait.strides,
        "distance_m": distance,
        "stance_fraction": gait.stance_fraction,
        "gait": gait_values,
        "final_position_m": [float(v) for v in end],
        "final_sigma_m": final_sigma,
        "final_sigma_ratio_filter_to_analytic": {"par": _ratio(s[0], s[2]),
                                                 "perp": _ratio(s[1], s[3])},
        "loop_closure_m": {
            "horizontal": horizontal, "3d": three_d,
            "horizontal_percent_of_distance": (100.0 * horizontal / distance
                                               if aligned and distance > 0 else None),
            "3d_percent_of_distance": (100.0 * three_d / distance
                                       if aligned and distance > 0 else None),
        },
        "rejections": dict(nav.rejections),
        "clipped": {k: nav.clipped[k] for k in CLIP_KEYS},
        "saturated_samples": nav.gate.saturated,
        "time_jumps": nav.time_jumps,
        "time_jump_resets": nav.jump_resets,
        "interleaving_detections": nav.gate.interleaving_detections,
        "gaps": nav.gaps,
        "realignments": nav.realignments,
        "alignment_refusals": dict(nav.aligner.refusals),
        "tilt_rejections": nav.tilt_rejections,  # stance samples refused a ZUPT (tilt test)
        "publish_rate_hz": rate_pub,
        "output_messages": dict(counts),
        "exact_predictor": exact_status,
        "walk_start_s": walk_start_s,
        "frame": "ENU (x east, y north, z up), origin at the sensor position at alignment",
        "config": cfg.to_flat(),
    }


def _report_title(bag, summary) -> str:
    closure = summary["loop_closure_m"]["horizontal"]
    path = Path(str(bag)).resolve()
    name = path.name if path.stem not in ("bag", "rosbag") else "/".join(path.parts[-2:])
    text = f"{name}: {summary['distance_m']:.1f} m, {summary['strides']} strides"
    if closure is not None:
        text += f", end - start {closure:.3f} m (horizontal)"
    return text
