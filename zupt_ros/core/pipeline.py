"""The streaming navigation pipeline: the one object the ROS node and the bag tool both drive.

`Navigator` takes IMU samples (time stamp s, gyro rad/s, specific force m/s^2, sensor frame),
passes them through its `InputGate` (the one set of input rules, shared with the ROS node and
the bag replay; saturated axes are used and flagged, see `zupt_ros.core.input_gate`), detects
stance, aligns at the first rest, runs the ZUPT-EKF and the online gait
estimate, and reports per sample the state with the filter's and the paper's analytic position
uncertainty along and across the walking direction.

Frames of every output: navigation frame NED (x north, y east, z down), origin at the sensor's
position at alignment, north defined by ``alignment.initial_yaw_deg`` (the IMU has no heading
reference). Attitude is C_bn of the sensor frame, reported as a quaternion (w, x, y, z).
Conversion to ENU (REP-103) happens only in the ROS adapters (`frames`).

`push` (one sample) and `run` (arrays) share the per-sample step; `run` only vectorises the
detector, whose decisions are identical to the streaming one's. So both give the same numbers.
`run` continues from the current state, so a long recording can be fed in chunks.
"""

from __future__ import annotations

import gc
import math
from dataclasses import dataclass, field

import numpy as np

from zupt_ros.core import analytic, analytic_bridge
from zupt_ros.core.alignment import Aligner
from zupt_ros.core.config import NavConfig
from zupt_ros.core.detectors import StreamingDetector
from zupt_ros.core.ekf import ZuptEkf, quaternion_to_dcm_tuple, relevel_quaternion
from zupt_ros.core.gait import GaitEstimator
from zupt_ros.core.input_gate import (
    RATE_ESTIMATE_SAMPLES,
    REJECTION_REASONS,
    InputGate,
    estimate_rate_hz,
)
from zupt_ros.core.kalman import ATT, BA, BG, NAV, POS, VEL
from zupt_ros.core.so3 import dcm_to_quaternion, euler_to_dcm
from zupt_ros.core.units import STANDARD_GRAVITY_M_S2

__all__ = ["REJECTION_REASONS", "NavResult", "NavState", "Navigator"]
_ZERO3 = (0.0, 0.0, 0.0)
_COV_FLUSH_ROWS = 2048  # covariance arrays held before they are copied into `run`'s output


@dataclass
class NavState:
    """The navigator's output for one sample (NED, SI). Arrays are copies."""

    t_s: float
    accepted: bool
    rejection: str | None
    aligned: bool
    stance: bool
    position_m: np.ndarray
    velocity_mps: np.ndarray
    attitude_q: tuple  # (w, x, y, z) of C_bn
    covariance: np.ndarray
    sigma_par_m: float
    sigma_perp_m: float
    sigma_par_analytic_m: float
    sigma_perp_analytic_m: float
    walking_direction_ne: tuple
    gyro_bias_rad_s: tuple  # the filter's gyro bias estimate (sensor frame; zeros for 9 states)

    @property
    def attitude_q_wxyz(self) -> np.ndarray:
        return np.array(self.attitude_q)

    @property
    def attitude_dcm(self) -> np.ndarray:
        """C_bn: sensor body to NED."""
        return quaternion_to_dcm_tuple(self.attitude_q)

    @property
    def position_covariance(self) -> np.ndarray:
        return self.covariance[POS, POS]


@dataclass
class NavResult:
    """Per-sample arrays from `Navigator.run` (N rows; NED, SI)."""

    t_s: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    attitude: np.ndarray  # quaternion (w, x, y, z) of C_bn
    position_covariance: np.ndarray
    velocity_covariance: np.ndarray
    attitude_covariance: np.ndarray
    stance: np.ndarray
    aligned: np.ndarray
    accepted: np.ndarray
    sigma_par: np.ndarray
    sigma_perp: np.ndarray
    sigma_par_analytic: np.ndarray
    sigma_perp_analytic: np.ndarray
    walking_direction_ne: np.ndarray = None  # (N, 2) unit (north, east) of the last stride
    gyro_bias: np.ndarray = None  # (N, 3) rad/s, the filter's gyro bias estimate (sensor frame)
    clipped_gyro: np.ndarray = None  # (N, 3) bool, gyro axes at or beyond full scale
    rejections: dict = field(default_factory=dict)
    clipped: dict = field(default_factory=dict)  # per-axis clip counts (`input_gate.CLIP_KEYS`)

    def __len__(self) -> int:
        return self.t_s.shape[0]


class Navigator:
    """Streaming ZUPT navigation. ``push`` one sample, or ``run`` whole arrays.

    ``gate``: the `InputGate` to use (a ROS adapter that applies the header rules first passes
    its own, whose counters outlive the navigator); default a new one from ``cfg.imu``.
    """

    def __init__(self, cfg: NavConfig | None = None, rate_hz: float | None = None,
                 gate: InputGate | None = None):
        self.cfg = cfg or NavConfig()
        self._rate_hint_user = rate_hz  # as given; `run` may infer `_rate_hint` from stamps
        self._rate_hint = rate_hz
        self._gate_given = gate
        self.gate = gate if gate is not None else InputGate(self.cfg.imu)
        self.gaps = 0
        self.realignments = 0
        c = self.cfg
        self.ekf = ZuptEkf(
            n_states=c.filter.states, arw_rad_per_sqrt_s=c.imu.arw_rad_per_sqrt_s,
            vrw_m_s_per_sqrt_s=c.imu.vrw_m_s_per_sqrt_s, zupt_sigma_mps=c.zupt.sigma_mps,
            gyro_bias_rw_rad_s_per_sqrt_s=c.imu.gyro_bias_rw_rad_s_per_sqrt_s,
            accel_bias_rw_m_s2_per_sqrt_s=c.imu.accel_bias_rw_m_s2_per_sqrt_s,
            zaru_sigma_rad_s=math.radians(c.zupt.zaru_sigma_deg_s),
            formulation=c.filter.formulation_used,
            gyro_clip_excess_rad_s=c.filter.clip_excess_rate_rad_s,
            zupt_correlation_s=c.zupt.correlation_s,
            gyro_scale_sigma=c.filter.gyro_scale_sigma,
            stance_velocity_sigma_mps=(  # 9 states: the paper's model, without it
                c.zupt.stance_velocity_sigma_mps if c.filter.states == 15 else 0.0))
        self.gait = GaitEstimator()
        self._max_gap_s, self._zaru = c.input.max_gap_s, c.zupt.zaru  # read once per sample
        self._detector = None  # built at the first samples, once the rate is known
        self._detector_params = None
        self._t_last = None
        self._steps = 0  # accepted samples navigated by this navigator
        self._aligned = False
        self._nav_start_t = None
        self.aligner = Aligner(c.alignment.rest_s, c.alignment.min_rest_s,
                               (c.alignment.gravity_min_m_s2, c.alignment.gravity_max_m_s2))
        self._position_keep = np.zeros(3)
        self._yaw_keep = math.radians(c.alignment.initial_yaw_deg)
        self._last_state = None
        self._last_state_steps = -1
        self._stance = False
        self.gravity_m_s2 = c.filter.gravity_m_s2 or float("nan")
        self._gait_version_seen = 0
        self._gait_rate_hz = float("nan")  # sample rate when the gait estimate last changed

    # -- public API ---------------------------------------------------------------------------
    @property
    def aligned(self) -> bool:
        return self._aligned

    @property
    def rejections(self) -> dict:
        """Rejected samples per reason (`REJECTION_REASONS`), the gate's counters."""
        return self.gate.rejections

    @property
    def clipped(self) -> dict:
        """Accepted samples at or beyond full scale, per axis (`input_gate.CLIP_KEYS`)."""
        return self.gate.clipped

    @property
    def rate_hz(self) -> float:
        """The input rate measured on the accepted stamps (`estimate_rate_hz` over the recent
        ones); the configured / inferred rate before two samples."""
        rate = self.gate.rate_hz
        if math.isnan(rate):
            return self._rate_hint or math.nan
        return rate

    @property
    def sample_rate_hz(self) -> float:
        """The rate the navigator works at (detector windows, per-sample noise, eqs. 11/12):
        the given ``rate_hz``, else inferred by `run` from the first `RATE_ESTIMATE_SAMPLES`
        accepted stamps (`estimate_rate_hz`, as the ROS node does); NaN before."""
        return self._rate_hint or math.nan

    def detector_params(self, rate_hz: float):
        g = self.cfg.filter.gravity_m_s2 or 9.80665
        return self.cfg.detector.to_params(rate_hz, g)

    def push(self, t_s: float, gyro_rad_s, accel_m_s2, stance_velocity_mps=None,
             stance: bool | None = None) -> NavState:
        """Process one sample; return the state for it (a rejected sample returns the last
        state, marked ``accepted=False`` with the reason). ``stance`` overrides the detector.
        """
        reason = self.feed(t_s, gyro_rad_s, accel_m_s2, stance_velocity_mps, stance)
        if reason is not None:
            return self._rejected_state(float(t_s), reason)
        return self._state(self._t_last)

    def feed(self, t_s: float, gyro_rad_s, accel_m_s2, stance_velocity_mps=None,
             stance: bool | None = None) -> str | None:
        """`push` without building the `NavState`: returns None if the sample was accepted,
        else the rejection reason. `state` gives the state after the last accepted sample, when
        it is wanted (the ROS node publishes a fraction of the samples)."""
        gyro, accel = _vector3(gyro_rad_s, "gyro_rad_s"), _vector3(accel_m_s2, "accel_m_s2")
        t = float(t_s)
        gate = self.gate
        reason = gate.check(t, gyro, accel)
        if reason is not None:
            return reason
        self._navigate(t, gyro, accel, stance_velocity_mps, stance, gate.last_clip_gyro)
        return None

    def feed_admitted(self, t_s: float, gyro_rad_s, accel_m_s2, stance_velocity_mps=None,
                      stance: bool | None = None, clipped_gyro_axes=None) -> None:
        """Navigate a sample that has passed this navigator's gate already (`InputGate.check`;
        the ROS node holds samples so until the rate is known). ``clipped_gyro_axes``: the
        gate's clip flags of that sample."""
        self._navigate(float(t_s), _vector3(gyro_rad_s, "gyro_rad_s"),
                       _vector3(accel_m_s2, "accel_m_s2"), stance_velocity_mps, stance,
                       clipped_gyro_axes)

    def _navigate(self, t, gyro, accel, stance_velocity_mps, stance, clipped_gyro_axes):
        if self._detector is None:
            rate = self._rate_hint
            if rate is None:
                raise ValueError("Navigator.push needs the sample rate: "
                                 "Navigator(cfg, rate_hz=...)")
            self._detector_params = self.detector_params(rate)
            self._detector = StreamingDetector(self._detector_params)
        decision = self._detector.update(gyro, accel)
        if stance is not None:
            decision = bool(stance)
        if stance_velocity_mps is not None:
            stance_velocity_mps = [float(c) for c in stance_velocity_mps]
        self._step(t, gyro, accel, decision, stance_velocity_mps, clipped_gyro_axes)
        if self.gait.version != self._gait_version_seen:
            self._note_gait()

    def state(self) -> NavState | None:
        """The state after the last accepted sample (None before any)."""
        if self._t_last is None:
            return None
        if self._last_state is not None and self._last_state_steps == self._steps:
            return self._last_state
        return self._state(self._t_last)

    @property
    def stance(self) -> bool:
        """The stance decision of the last accepted sample."""
        return self._stance

    def run(self, t_s, gyro_rad_s, accel_m_s2, stance=None, stance_velocity_mps=None,
            keep_full_covariance: bool = False, header_codes=None) -> NavResult:
        """Process arrays (N,), (N,3), (N,3); return per-sample arrays (`NavResult`).

        The cyclic garbage collector (process-wide) is paused during the per-sample loop.

        ``stance`` (N,) bool overrides the detector (e.g. a simulator's true stance);
        ``stance_velocity_mps`` (N,3) is what the ZUPT measures during stance (default zero);
        ``header_codes`` (N,) the codes of `InputGate.check_headers` (rows it rejected stay
        rejected; their ``t_s`` is not read).
        """
        t = np.asarray(t_s, dtype=float).reshape(-1)
        gyro = np.asarray(gyro_rad_s, dtype=float)
        accel = np.asarray(accel_m_s2, dtype=float)
        n = t.shape[0]
        if gyro.shape != (n, 3) or accel.shape != (n, 3):
            raise ValueError(f"expected t (N,), gyro (N,3), accel (N,3); got {t.shape}, "
                             f"{gyro.shape}, {accel.shape}")
        svel = None if stance_velocity_mps is None else np.asarray(stance_velocity_mps, float)
        if svel is not None and svel.shape != (n, 3):
            raise ValueError(f"stance_velocity_mps must be (N, 3) = ({n}, 3), got {svel.shape}")
        if n == 0:
            empty = np.zeros(0)
            return NavResult(
                t_s=t, position=np.zeros((0, 3)), velocity=np.zeros((0, 3)),
                attitude=np.zeros((0, 4)), position_covariance=np.zeros((0, 3, 3)),
                velocity_covariance=np.zeros((0, 3, 3)), attitude_covariance=np.zeros((0, 3, 3)),
                stance=np.zeros(0, bool), aligned=np.zeros(0, bool), accepted=np.zeros(0, bool),
                sigma_par=empty, sigma_perp=empty, sigma_par_analytic=empty,
                sigma_perp_analytic=empty, walking_direction_ne=np.zeros((0, 2)),
                gyro_bias=np.zeros((0, 3)), clipped_gyro=np.zeros((0, 3), bool),
                rejections=dict(self.rejections), clipped=dict(self.clipped))
        # 1. The input gate (time order depends on the last accepted sample: sequential).
        ok, _, clip_gyro = self.gate.check_batch(t, gyro, accel, header_codes)
        # 2. Stance detection on the accepted samples, vectorised, continuing the stream.
        decisions = np.zeros(n, dtype=bool)
        idx = np.flatnonzero(ok)
        if idx.size:
            if self._detector is None:
                rate = self._rate_hint or _inferred_rate(t[idx[:RATE_ESTIMATE_SAMPLES]])
                self._rate_hint = rate
                self._detector_params = self.detector_params(rate)
                self._detector = StreamingDetector(self._detector_params)
            decisions[idx], _ = self._detector.update_batch(gyro[idx], accel[idx])
        if stance is not None:
            decisions = np.asarray(stance, dtype=bool).reshape(n) & ok

        # 3. The filter, one sample at a time (the same step as `push`). Per-sample values are
        # collected in Python lists (far cheaper than numpy item assignment) and converted once;
        # what follows from the inputs alone (clock, stance) is filled in vectorised afterwards.
        n_states = self.cfg.filter.states
        out_cov = np.empty((n, n_states, n_states)) if keep_full_covariance else None
        out_cov9 = np.empty((n, 9, 9))  # attitude, velocity, position blocks (standard, NED)
        t_last_before, stance_before = self._t_last, self._stance
        pos_rows, vel_rows, q_rows, aligned_rows, gait_rows, bias_rows = [], [], [], [], [], []
        cov_refs = []  # ekf.cov is a fresh array after every step, never changed in place
        cov_done = 0
        gait = self.gait
        snapshots = {gait.version: self._gait_tuple()}
        # Python floats: the per-sample scalar arithmetic is several times faster on them.
        svel_list = [None] * n if svel is None else svel.tolist()
        clip_list = [None] * n
        for k in np.flatnonzero(clip_gyro.any(axis=1)).tolist():
            clip_list[k] = tuple(clip_gyro[k].tolist())
        ekf, step = self.ekf, self._step
        # The loop makes only acyclic objects (floats, tuples, arrays), hundreds of thousands of
        # them in a long chunk: the cyclic garbage collector is paused meanwhile (~4 % faster).
        gc_was_enabled = gc.isenabled()
        gc.disable()
        try:
            for ok_k, t_k, gyro_k, accel_k, stance_k, svel_k, clip_k in zip(
                    ok.tolist(), t.tolist(), gyro.tolist(), accel.tolist(), decisions.tolist(),
                    svel_list, clip_list, strict=True):
                if ok_k:
                    step(t_k, gyro_k, accel_k, stance_k, svel_k, clip_k)
                    if gait.version != self._gait_version_seen:
                        self._note_gait()
                        snapshots.setdefault(gait.version, self._gait_tuple())
                if self._aligned:
                    pos_rows.append(ekf.pos)
                    vel_rows.append(ekf.vel)
                    aligned_rows.append(True)
                else:
                    pos_rows.append(self._position_keep)
                    vel_rows.append(_ZERO3)
                    aligned_rows.append(False)
                q_rows.append(ekf.q)
                bias_rows.append(ekf.bg)
                cov_refs.append(ekf.cov)
                gait_rows.append(gait.version)
                if len(cov_refs) == _COV_FLUSH_ROWS:
                    cov_done = self._flush_covariances(cov_refs, cov_done, out_cov9, out_cov)
        finally:
            if gc_was_enabled:
                gc.enable()
        self._flush_covariances(cov_refs, cov_done, out_cov9, out_cov)
        out_pos = np.array(pos_rows, dtype=float).reshape(n, 3)
        out_vel = np.array(vel_rows, dtype=float).reshape(n, 3)
        out_q = np.array(q_rows, dtype=float).reshape(n, 4)
        out_aligned = np.array(aligned_rows, dtype=bool)
        out_gait = np.array(gait_rows, dtype=np.int64)
        # The navigation start time is set once, at the first alignment.
        out_nav_t = np.where(out_aligned, np.nan if self._nav_start_t is None
                             else self._nav_start_t, np.nan)
        # Clock and stance of a rejected row are those of the last accepted sample.
        last_ok = np.maximum.accumulate(np.where(ok, np.arange(n), -1))
        t_eval = np.where(last_ok >= 0, t[np.maximum(last_ok, 0)],
                          np.nan if t_last_before is None else t_last_before)
        out_stance = np.where(last_ok >= 0, decisions[np.maximum(last_ok, 0)], stance_before)
        out_pcov = out_cov9[:, POS, POS]
        # A rejected row repeats the last state: its sigmas are those at the last accepted time.
        sig, direction = self._sigmas_batch(t_eval, ok, out_pcov, out_nav_t, out_gait,
                                            snapshots)
        res = NavResult(
            t_s=t, position=out_pos, velocity=out_vel, attitude=out_q,
            position_covariance=out_pcov, velocity_covariance=out_cov9[:, VEL, VEL],
            attitude_covariance=out_cov9[:, ATT, ATT], stance=out_stance, aligned=out_aligned,
            accepted=ok,
            sigma_par=sig[0], sigma_perp=sig[1], sigma_par_analytic=sig[2],
            sigma_perp_analytic=sig[3], walking_direction_ne=direction,
            gyro_bias=np.array(bias_rows, dtype=float).reshape(n, 3), clipped_gyro=clip_gyro,
            rejections=dict(self.rejections), clipped=dict(self.clipped))
        if out_cov is not None:
            res.covariance = out_cov
        return res

    @staticmethod
    def _flush_covariances(cov_refs, done, out_cov9, out_cov) -> int:
        """Copy the collected covariance arrays into the output rows; empties ``cov_refs``."""
        if cov_refs:
            block = np.array(cov_refs)
            out_cov9[done:done + len(cov_refs)] = block[:, NAV, NAV]
            if out_cov is not None:
                out_cov[done:done + len(cov_refs)] = block
            done += len(cov_refs)
            cov_refs.clear()
        return done

    def reset(self) -> None:
        """Re-initialise: navigation restarts at the next rest from the origin. A gate given at
        construction is kept (`InputGate.restart`: counters continue), else a new one is made."""
        gate = self._gate_given
        if gate is not None:
            gate.configure(self.cfg.imu)
            gate.restart()
        self.__init__(self.cfg, self._rate_hint_user, gate)

    # -- internals ----------------------------------------------------------------------------
    def _step(self, t, gyro, accel, stance, stance_velocity, clipped_gyro_axes) -> None:
        """One accepted sample. ``clipped_gyro_axes``: the gate's per-axis clip flags or None."""
        dt = None if self._t_last is None else t - self._t_last
        self._t_last = t
        self._steps += 1
        self._stance = stance
        if self._aligned and dt is not None and dt > self._max_gap_s:
            # A gap: the motion across it is unknown. Pause and re-align at the next rest,
            # keeping position and heading (their covariance is kept too).
            self.gaps += 1
            self._position_keep = self.ekf.p.copy()
            self._yaw_keep = self.ekf.yaw_rad
            self._aligned = False
            self.realignments += 1
            self.aligner.reset()
        if not self._aligned:
            if dt is not None and dt > self._max_gap_s:
                self.aligner.reset()  # a rest does not span a gap
            rest = self.aligner.update(t, gyro, accel, stance)
            if rest is not None:
                self._initialize(gyro, accel, t, rest)
            return
        ekf = self.ekf
        ekf.propagate(dt, gyro, accel, clipped_gyro_axes=clipped_gyro_axes)
        if stance:
            ekf.zero_velocity_update(stance_velocity)
            if self._zaru:
                ekf.zero_angular_rate_update(gyro)
        self.gait.update(t, stance, ekf.pos[0], ekf.pos[1])

    def _initialize(self, gyro, accel, t, rest) -> None:
        """Level from the mean specific force of the `alignment.Rest`. The first time, yaw comes
        from the config; after a gap the attitude is re-levelled by the smallest rotation,
        keeping the heading (well defined for any mounting, unlike an Euler yaw near pitch
        +-90 deg). Gravity: the configured value, else |mean f| of a full rest, else (a short
        stance, whose mean holds the foot's residual acceleration) standard gravity."""
        cfg = self.cfg
        f = np.array(rest.mean_specific_force_m_s2)
        gravity = cfg.filter.gravity_m_s2 or (rest.gravity_m_s2 if rest.full
                                               else STANDARD_GRAVITY_M_S2)
        self.gravity_m_s2 = gravity
        first = self._nav_start_t is None
        if first:
            roll, pitch = rest.roll_pitch_rad()
            q_bn = dcm_to_quaternion(euler_to_dcm(roll, pitch, self._yaw_keep))
        else:
            q_bn = relevel_quaternion(self.ekf.q, f)
        rate = self._rate_hint or self.rate_hz
        tilt_sigma = rest.tilt_sigma_rad(cfg.imu.vrw_m_s_per_sqrt_s, rate,
                                         math.radians(cfg.alignment.tilt_sigma_floor_deg))
        ns = cfg.filter.states
        cov0 = np.zeros((ns, ns)) if first else self.ekf.cov.copy()
        tilt = slice(ATT.start, ATT.start + 2)  # roll and pitch errors
        cov0[tilt, :] = 0.0
        cov0[:, tilt] = 0.0
        cov0[VEL, :] = 0.0
        cov0[:, VEL] = 0.0
        cov0[0, 0] = cov0[1, 1] = tilt_sigma**2
        if first:
            cov0[2, 2] = math.radians(cfg.alignment.initial_heading_sigma_deg) ** 2
        cov0[3, 3] = cov0[4, 4] = cov0[5, 5] = cfg.zupt.sigma_mps**2
        bias = None
        if ns == 15 and first:
            cov0[BG, BG] = np.eye(3) * cfg.imu.gyro_bias_sigma_rad_s**2
            cov0[BA, BA] = np.eye(3) * cfg.imu.accel_bias_sigma_m_s2**2
            # Levelling on the raw specific force tilts the estimate by the accelerometer
            # bias: phi_xy = L b_a with L = [[0, 1/g, 0], [-1/g, 0, 0]] C_bn (first order), so
            # the tilt errors carry the bias's variance and are fully correlated with it.
            lev = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]) / gravity @ (
                quaternion_to_dcm_tuple(q_bn))
            cov_ba = cov0[BA, BA]
            cov0[tilt, tilt] += lev @ cov_ba @ lev.T
            cov0[tilt, BA] = lev @ cov_ba
            cov0[BA, tilt] = cov0[tilt, BA].T
        if cfg.alignment.estimate_gyro_bias and first:
            bias = np.array(rest.mean_angular_rate_rad_s)
        self.ekf.initialize(q_bn, gravity, gyro, accel, cov0, position_m=self._position_keep,
                            gyro_bias_rad_s=bias)
        self._aligned = True
        if first:
            self._nav_start_t = t

    def _note_gait(self) -> None:
        """Record the sample rate (`sample_rate_hz`) with a new gait estimate."""
        self._gait_version_seen = self.gait.version
        self._gait_rate_hz = self._rate_hint or math.nan

    def _analytic(self, time_s, gait_tuple):
        """Eqs. (11)/(12) (`analytic.analytic_bounds`) for a gait snapshot; NaN if not known."""
        stride, stance, speed, _, _, rate = gait_tuple
        if not (stride > stance > 0 and speed >= 0 and rate > 0):
            return math.nan, math.nan
        c = self.cfg
        b = analytic.analytic_bounds(
            time_s, stride_period_s=stride, stance_s=stance, rate_hz=rate,
            zupt_sigma_mps=c.zupt.sigma_mps, arw_rad_per_sqrt_s=c.imu.arw_rad_per_sqrt_s,
            mean_speed_mps=speed,
            initial_heading_sigma_rad=math.radians(c.alignment.initial_heading_sigma_deg))
        return b.sigma_parallel_m, b.sigma_perpendicular_m

    def _gait_tuple(self):
        return (*self.gait.snapshot(), self._gait_rate_hz)

    def _sigmas(self, t):
        """(filter sigma_par, sigma_perp, analytic sigma_par, sigma_perp) at time t."""
        if not self._aligned:
            return (math.nan, math.nan, math.nan, math.nan)
        c = self.ekf.cov
        g = self.gait
        par, perp = analytic_bridge.directional_sigmas(float(c[6, 6]), float(c[6, 7]),
                                                       float(c[7, 7]), *g.direction_ne)
        a_par, a_perp = self._analytic(max(t - self._nav_start_t, 0.0), self._gait_tuple())
        return (float(par), float(perp), float(a_par), float(a_perp))

    def _sigmas_batch(self, t, ok, pcov, nav_start_t, gait_version, snapshots):
        """`_sigmas` for every sample of a `run` call, vectorised per gait estimate."""
        versions = np.array(sorted(snapshots))
        table = np.array([snapshots[v] for v in versions.tolist()])
        row = np.searchsorted(versions, gait_version)
        g = table[row]
        par, perp = analytic_bridge.directional_sigmas(pcov[:, 0, 0], pcov[:, 0, 1],
                                                       pcov[:, 1, 1], g[:, 3], g[:, 4])
        a_par = np.full(t.shape[0], np.nan)
        a_perp = np.full(t.shape[0], np.nan)
        aligned = ~np.isnan(nav_start_t)
        for i, v in enumerate(versions.tolist()):
            idx = np.flatnonzero((row == i) & aligned)
            if idx.size:
                tt = np.maximum(t[idx] - nav_start_t[idx], 0.0)
                a_par[idx], a_perp[idx] = self._analytic(tt, snapshots[v])
        par[~aligned] = np.nan
        perp[~aligned] = np.nan
        return (par, perp, a_par, a_perp), g[:, 3:5]

    def _state(self, t) -> NavState:
        ekf = self.ekf
        sig = self._sigmas(t)
        st = NavState(
            t_s=t, accepted=True, rejection=None, aligned=self._aligned, stance=self._stance,
            position_m=(ekf.p if self._aligned else self._position_keep).copy(),
            velocity_mps=ekf.v.copy() if self._aligned else np.zeros(3),
            attitude_q=ekf.q, covariance=ekf.cov.copy(), sigma_par_m=sig[0],
            sigma_perp_m=sig[1], sigma_par_analytic_m=sig[2], sigma_perp_analytic_m=sig[3],
            walking_direction_ne=self.gait.direction_ne, gyro_bias_rad_s=ekf.bg)
        self._last_state = st
        self._last_state_steps = self._steps  # the navigated-sample count it describes
        return st

    def _rejected_state(self, t, reason) -> NavState:
        last = self.state()  # the last accepted sample's (built here if `feed` was used)
        if last is None:
            last = self._state(t)
        out = NavState(**{**last.__dict__, "accepted": False, "rejection": reason})
        return out


def _vector3(v, name: str) -> tuple:
    """A 3-vector (any sequence or array of 3 numbers) as a tuple of Python floats."""
    if isinstance(v, np.ndarray):
        if v.size != 3:
            raise ValueError(f"{name} must have 3 components, got shape {v.shape}")
        return tuple(v.astype(float).reshape(3).tolist())
    out = tuple(float(c) for c in v)
    if len(out) != 3:
        raise ValueError(f"{name} must have 3 components, got {len(out)}")
    return out


def _inferred_rate(t: np.ndarray) -> float:
    rate = estimate_rate_hz(t)
    if math.isnan(rate):
        raise ValueError("cannot infer the sample rate from fewer than two time stamps")
    return rate
