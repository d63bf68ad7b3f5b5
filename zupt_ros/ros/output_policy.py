"""The output policy: what zupt_node publishes when, and what each message holds (numpy only).

One set of rules for the live node (`ZuptNode`, which serialises the records as rclpy
messages) and the offline replay (`zupt_ros.cli.replay`, which CDR-encodes the same records
into its output bag), so both give the same messages for the same input.

When (`PublicationSchedule`, over accepted samples only; stamps are IMU header stamps, ns):

- a *tick* is the first accepted sample at or after each point of a grid of period
  round(1e9 / ``node.publish_rate_hz``) ns that starts at the first accepted sample;
- ``~/stance``: at every tick and at every change of the stance flag (also before alignment);
- ``~/walking_direction``, ``~/analytic_pose`` (once the gait is known), ``~/odom``,
  ``~/pose``: while aligned, at ticks, at the first sample of each aligned stretch and, with
  ``node.publish_on_stance``, at each stance onset. All of one sample carry its stamp and go
  out together, in that order (`NAVIGATION_ORDER`): the pose LAST, so a downstream monitor that
  pairs in its pose callback already holds the bound and the direction of that stamp (DDS
  keeps the order per topic only, so a robust monitor pairs in every callback, as
  `zupt_ros.core.monitor` does);
- ``~/path``: one pose per footfall: at the first sample of each aligned stretch and at each
  stance onset that follows a swing of at least `FOOTFALL_MIN_SWING_S` (a stance split by a
  shorter swing, a detector flicker, is one footfall).
- TF (`transform_record`): odom -> the child frame (`child_frame_id`) with each ``~/pose``.

What (`navigation_records`): ENU (REP-103) records built with `zupt_ros.ros.frames`, the one
NED -> ENU conversion: position (m), orientation quaternion (x, y, z, w) of the sensor frame,
the 6x6 pose covariance (x, y, z, rot x, rot y, rot z), the body-frame twist (velocity m/s, gyro
less the filter's gyro bias rad/s) with its first-order covariance, and the analytic pose
covariance (the path-aware bound of `zupt_ros.core.path_bound`, eqs. 11/12 on a straight walk,
along / across the walking direction) and the walking direction itself (unit vector, ENU,
z = 0). Header stamps are the stamps of the IMU samples that produced them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from zupt_ros.ros import frames

__all__ = ["DEFAULT_CHILD_FRAME", "FOOTFALL_MIN_SWING_S", "NAVIGATION", "NAVIGATION_ORDER",
           "PATH", "STANCE", "NavigationRecords", "PublicationSchedule", "TransformRecord",
           "child_frame_id", "navigation_records", "state_records", "transform_record"]

#: `PublicationSchedule.step` flags.
STANCE, NAVIGATION, PATH = 1, 2, 4
#: Publication order of the per-sample outputs of one stamp (node names): the pose last.
NAVIGATION_ORDER = ("~/walking_direction", "~/analytic_pose", "~/odom", "~/pose")
_NS_PER_S = 1_000_000_000
#: Shortest swing between two footfalls of ~/path (s). Measured on the x-io walk with the
#: default detector: the swings that split one stance last 0.005-0.17 s, real swings 0.73 s
#: or more; a running swing lasts 0.35 s or more (stride 0.5-0.7 s, stance 0.15-0.25 s).
FOOTFALL_MIN_SWING_S = 0.3
#: Child frame when neither ``frames.body`` nor the IMU messages name one (REP-145).
DEFAULT_CHILD_FRAME = 'imu_link'


def child_frame_id(body_frame: str, imu_frame_id: str | None) -> str:
    """The child frame of ~/odom and the TF: ``frames.body`` if set, else the IMU messages'
    header frame_id, else `DEFAULT_CHILD_FRAME`."""
    return body_frame or imu_frame_id or DEFAULT_CHILD_FRAME


class PublicationSchedule:
    """The publication rules above, sample by sample (`step`) or for a chunk (`select`, the
    same decisions: it runs `step` over the accepted samples)."""

    def __init__(self, publish_rate_hz: float, publish_on_stance: bool = False):
        self.configure(publish_rate_hz, publish_on_stance)
        self.reset()

    def configure(self, publish_rate_hz: float, publish_on_stance: bool) -> None:
        """New ``node.*`` settings: the grid restarts at the next accepted sample."""
        self.period_ns = max(1, round(_NS_PER_S / float(publish_rate_hz)))
        self.publish_on_stance = bool(publish_on_stance)
        self.next_tick_ns = None
        self._min_swing_ns = round(FOOTFALL_MIN_SWING_S * _NS_PER_S)
        self._last_ns = None

    def reset(self) -> None:
        """A new navigation (node reset): no previous stance, not aligned, a new grid."""
        self.next_tick_ns = None
        self.stance_prev = False
        self.aligned_prev = False
        self.stance_end_ns = None  # stamp of the last stance sample before the current swing
        self._last_ns = None

    def step(self, stamp_ns: int, stance: bool, aligned: bool) -> int:
        """Flags (`STANCE` | `NAVIGATION` | `PATH`) of one accepted sample."""
        prev = self.stance_prev
        onset = stance and not prev
        changed = stance != prev
        self.stance_prev = stance
        footfall = False
        if onset:
            end = self.stance_end_ns
            footfall = end is None or stamp_ns - end >= self._min_swing_ns
        elif prev and not stance:
            self.stance_end_ns = self._last_ns
        self._last_ns = stamp_ns
        nxt = self.next_tick_ns
        tick = nxt is None or stamp_ns >= nxt
        if tick:
            period = self.period_ns
            if nxt is None:
                self.next_tick_ns = stamp_ns + period
            else:
                self.next_tick_ns = nxt + ((stamp_ns - nxt) // period + 1) * period
        flags = STANCE if tick or changed else 0
        if not aligned:
            self.aligned_prev = False
            self.stance_end_ns = None
            return flags
        first = not self.aligned_prev
        self.aligned_prev = True
        if tick or first or (onset and self.publish_on_stance):
            flags |= NAVIGATION
        if footfall or first:
            flags |= PATH
        return flags

    def select(self, stamps_ns, accepted, stance, aligned):
        """(stance, navigation, path) sample indices of one chunk (sorted int arrays): the
        decisions of `step` over the accepted samples, in numpy when their stamps do not
        decrease (`_select_sorted`), else by `step` itself."""
        idx = np.flatnonzero(accepted)
        stamps = np.asarray(stamps_ns, dtype=np.int64)[idx]
        if idx.size and not (stamps[1:] < stamps[:-1]).any():
            flags = self._select_sorted(stamps, np.asarray(stance, dtype=bool)[idx],
                                        np.asarray(aligned, dtype=bool)[idx])
            return tuple(idx[flags & bit != 0].astype(np.int64)
                         for bit in (STANCE, NAVIGATION, PATH))
        out = ([], [], [])
        step = self.step
        for k, s, st, al in zip(idx.tolist(), stamps.tolist(),
                                np.asarray(stance)[idx].tolist(),
                                np.asarray(aligned)[idx].tolist(), strict=True):
            flags = step(s, st, al)
            if flags:
                if flags & STANCE:
                    out[0].append(k)
                if flags & NAVIGATION:
                    out[1].append(k)
                if flags & PATH:
                    out[2].append(k)
        return tuple(np.array(x, dtype=np.int64) for x in out)

    def _select_sorted(self, s, st, al) -> np.ndarray:
        """`step` flags (N,) of accepted samples with non-decreasing stamps ``s`` (ns), stance
        ``st`` and aligned ``al``, and the state left as `step` leaves it. The grid never moves
        once started: with next tick N0, a sample ticks iff its cell floor((s - N0) / period)
        exceeds the previous sample's (and -1); the end of the last stance, which footfalls
        are timed from, is the stamp before the last stance -> swing change unless a sample
        since was not aligned."""
        n, period = s.shape[0], self.period_ns
        nxt = self.next_tick_ns
        start = int(s[0]) + period if nxt is None else nxt  # N0
        cell = (s - start) // period
        tick = cell > np.maximum(np.concatenate([[-1], cell[:-1]]), -1)
        if nxt is None:
            tick[0] = True
        self.next_tick_ns = start + (max(int(cell[-1]), -1) + 1) * period
        prev = np.concatenate([[self.stance_prev], st[:-1]])
        onset, changed, ends = st & ~prev, st != prev, prev & ~st
        last_before = np.concatenate([[-1 if self._last_ns is None else self._last_ns],
                                      s[:-1]])  # -1: none
        no_last = np.zeros(n, dtype=bool)
        no_last[0] = self._last_ns is None
        # the stance end after each sample: set at a change to swing, unset where not aligned
        event = ends | ~al
        last_event = np.maximum.accumulate(np.where(event, np.arange(n), -1))
        end_after = last_before[np.maximum(last_event, 0)]
        end_none = np.where(last_event >= 0, ~al[np.maximum(last_event, 0)] | no_last[
            np.maximum(last_event, 0)], self.stance_end_ns is None)
        end_after = np.where(last_event >= 0, end_after,
                             0 if self.stance_end_ns is None else self.stance_end_ns)
        end_seen = np.concatenate([[end_after[-1]], end_after[:-1]])  # the value before each
        none_seen = np.concatenate([[end_none[-1]], end_none[:-1]])
        end_seen[0] = 0 if self.stance_end_ns is None else self.stance_end_ns
        none_seen[0] = self.stance_end_ns is None
        footfall = onset & (none_seen | (s - end_seen >= self._min_swing_ns))
        first = al & ~np.concatenate([[self.aligned_prev], al[:-1]])
        nav = tick | first
        if self.publish_on_stance:
            nav |= onset
        flags = np.where(tick | changed, STANCE, 0)
        flags |= np.where(al & nav, NAVIGATION, 0)
        flags |= np.where(al & (footfall | first), PATH, 0)
        self.stance_prev, self.aligned_prev = bool(st[-1]), bool(al[-1])
        self.stance_end_ns = None if end_none[-1] else int(end_after[-1])
        self._last_ns = int(s[-1])
        return flags


@dataclass
class NavigationRecords:
    """N navigation outputs (ENU, SI), row k for the IMU sample stamped ``stamp_ns[k]``."""

    stamp_ns: np.ndarray  # (N,) int64
    position_m: np.ndarray  # (N, 3) ENU
    orientation_xyzw: np.ndarray  # (N, 4) sensor frame in ENU
    pose_covariance: np.ndarray  # (N, 6, 6) ROS order, ENU
    linear_velocity_m_s: np.ndarray  # (N, 3) sensor frame
    angular_velocity_rad_s: np.ndarray  # (N, 3) sensor frame, gyro less its bias estimate
    twist_covariance: np.ndarray  # (N, 6, 6) sensor frame
    has_analytic: np.ndarray  # (N,) bool: the gait is known, ~/analytic_pose goes out
    analytic_covariance: np.ndarray  # (N, 6, 6); rows without analytic bounds are NaN
    walking_direction: np.ndarray = None  # (N, 3) unit vector, ENU (z = 0)

    def __len__(self) -> int:
        return self.stamp_ns.shape[0]


def navigation_records(stamps_ns, position_ned, attitude_wxyz, velocity_ned, covariance,
                       gyro_rad_s, gyro_bias_rad_s, sigma_par_analytic_m,
                       sigma_perp_analytic_m, walking_direction_ne,
                       gyro_variance_rad2_s2: float) -> NavigationRecords:
    """The navigation records of N samples of navigator output (NED, SI): (N,) stamps, (N, 3)
    position, (N, 4) C_bn quaternion (w, x, y, z), (N, 3) velocity, (N, n, n) filter covariance
    (n = 9 or 15), (N, 3) gyro and its bias estimate, (N,) analytic sigmas, (N, 2) walking
    direction (north, east). ``gyro_variance_rad2_s2``: per-sample white gyro noise
    (ARW^2 x sample rate) for the twist covariance."""
    stamps = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
    a_par = np.asarray(sigma_par_analytic_m, dtype=float)
    a_perp = np.asarray(sigma_perp_analytic_m, dtype=float)
    fields = _enu_fields(position_ned, attitude_wxyz, velocity_ned, covariance, gyro_rad_s,
                         gyro_bias_rad_s, a_par, a_perp,
                         np.asarray(walking_direction_ne, dtype=float), gyro_variance_rad2_s2)
    return NavigationRecords(stamps, *fields)


def state_records(state, stamp_ns: int, gyro_rad_s,
                  gyro_variance_rad2_s2: float) -> NavigationRecords:
    """`navigation_records` of one `NavState` (the node's path: one row), equal to it bit for
    bit: the same `frames` functions, on one sample (their plain-float path, about 5x cheaper
    than a stack of one)."""
    fields = _enu_fields(state.position_m, state.attitude_q, state.velocity_mps,
                         state.covariance, gyro_rad_s, state.gyro_bias_rad_s,
                         float(state.sigma_par_analytic_m), float(state.sigma_perp_analytic_m),
                         state.walking_direction_ne, gyro_variance_rad2_s2)
    p, q, pose, v, w, twist, known, analytic, d = fields
    return NavigationRecords(np.array([stamp_ns], dtype=np.int64), p[None], q[None],
                             pose[None], v[None], w[None], twist[None], np.array([known]),
                             analytic[None], d[None])


def _enu_fields(position_ned, attitude_wxyz, velocity_ned, covariance, gyro_rad_s,
                gyro_bias_rad_s, a_par, a_perp, walking_direction_ne, gyro_variance_rad2_s2):
    """The `NavigationRecords` fields after the stamps, for a stack (leading axis N) or one
    sample, all from `frames` (the one NED -> ENU conversion)."""
    cov = np.asarray(covariance, dtype=float)
    q_wxyz = np.asarray(attitude_wxyz, dtype=float)
    v_ned = np.asarray(velocity_ned, dtype=float)
    c_bn = frames.c_bn_of_quaternion(q_wxyz)
    pose_cov = frames.pose_covariance_enu(cov)
    if cov.ndim == 2:  # one sample
        known = math.isfinite(a_par) and math.isfinite(a_perp)
        analytic = (frames.analytic_pose_covariance_enu(pose_cov, a_par, a_perp,
                                                        walking_direction_ne)
                    if known else np.full((6, 6), np.nan))
    else:
        known = np.isfinite(a_par) & np.isfinite(a_perp)
        analytic = np.full_like(pose_cov, np.nan)
        if known.any():
            analytic[known] = frames.analytic_pose_covariance_enu(
                pose_cov[known], a_par[known], a_perp[known], walking_direction_ne[known])
    return (frames.ned_to_enu_vector(position_ned),
            frames.attitude_wxyz_to_enu_quaternion_xyzw(q_wxyz), pose_cov,
            frames.body_velocity(c_bn, v_ned),
            np.asarray(gyro_rad_s, dtype=float) - np.asarray(gyro_bias_rad_s, dtype=float),
            frames.twist_covariance_body(cov, c_bn, v_ned, gyro_variance_rad2_s2),
            known, analytic, frames.walking_direction_enu(walking_direction_ne))


@dataclass(frozen=True)
class TransformRecord:
    """One odom -> child transform (geometry_msgs/TransformStamped content): the pose of the
    child (sensor) frame in the ENU world frame."""

    stamp_ns: int
    parent_frame: str
    child_frame: str
    translation_m: tuple  # (x, y, z) ENU
    rotation_xyzw: tuple  # unit quaternion, child frame in ENU


def transform_record(rec: NavigationRecords, row: int, parent_frame: str,
                     child_frame: str) -> TransformRecord | None:
    """The TF of one navigation record row (the same position and orientation as ~/pose);
    None if they are not finite (no transform is better than a broken tree)."""
    p = np.asarray(rec.position_m[row], dtype=float)
    q = np.asarray(rec.orientation_xyzw[row], dtype=float)
    norm = float(np.linalg.norm(q))
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q)) and norm > 0.0):
        return None
    return TransformRecord(int(rec.stamp_ns[row]), parent_frame, child_frame,
                           tuple(float(c) for c in p), tuple(float(c) for c in q / norm))
