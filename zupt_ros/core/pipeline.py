"""The streaming navigation pipeline: the one object the ROS node and the bag tool both drive.

`Navigator` takes IMU samples (time stamp s, gyro rad/s, specific force m/s^2, sensor frame),
passes them through its `InputGate` (the one set of input rules, shared with the ROS node and
the bag replay; saturated axes are used and flagged, see `zupt_ros.core.input_gate`), detects
stance, aligns at the first rest, runs the ZUPT-EKF and the online gait
estimate, and reports per sample the state with the filter's and the analytic position
uncertainty along and across the walking direction. The analytic sigmas are the path-aware form
of the paper's eqs. (11)/(12) (`zupt_ros.core.path_bound`: the heading error of every earlier
stride acts perpendicular to that stride's direction), which equals eqs. (11)/(12) on a straight
walk; the straight-walk equations themselves stay in `zupt_ros.core.analytic`.

Frames of every output: navigation frame NED (x north, y east, z down), origin at the sensor's
position at alignment, north defined by ``alignment.initial_yaw_deg`` (an ENU yaw, converted
once in `config.AlignmentConfig.initial_yaw_ned_rad`; the IMU has no heading reference).
Attitude is C_bn of the sensor frame, reported as a quaternion (w, x, y, z).
Conversion to ENU (REP-103) happens only in the ROS adapters (`frames`).

`push` / `feed` (one sample) take the compiled per-sample stream (`kernel.Stream`: the gate's
rules for an in-order sample, the detector, the filter step and the gait's counting in one C
call, the navigator's Python objects held aside meanwhile and brought up to date when read) for
ordinary samples of an aligned navigation, and the Python per-sample step (`_step`) for the
others and where the kernel is not built; `run` (arrays) navigates the runs of aligned samples
in the compiled kernel (`zupt_ros.core.kernel`, the same arithmetic, equal to rounding; the
Python step where the kernel is not built) and vectorises the detector, whose decisions are
identical to the streaming one's. So all give the same numbers.
`run` continues from the current state, so a long recording can be fed in chunks.

Time jumps (`zupt_ros.core.input_gate`): a confirmed backward jump re-initialises the
navigation at the new time line's first sample (as `reset`, counted in ``jump_resets``; the
gate, its counters and the sample rate are kept), then navigates the samples held until the
confirmation and the confirming one (`InputGate.replayed`, in `feed`, `queue` and across `run`
chunks alike); a forward one is a gap (the held samples navigated before the confirming one). A
jump that moves the gate's epoch (the line left held fewer than `JUMP_CONFIRM_SAMPLES` samples:
a bogus first stamp) restarts the navigation there too, in the new time base (`run` returns
those rows' ``t_s`` in it).

Clipped gyro samples go through one `clip_repair.PeakRepair` on every path: held until the clip
has ended (with the touchdown fit, until the swing's footfall; its strapdown is this
navigator's, `_strapdown_velocities`), then navigated with the rebuilt peak. While samples are
held, the output for a new sample (`push`'s state, a `run` row) is that of the last navigated
sample, except while a swing's
rebuilt samples wait for the touchdown fit (`clip_repair`, up to a swing long): then its position,
velocity and attitude are the strapdown's through the waiting samples, their clips as the
parabola rebuilt them, from the filter's state (no ZUPT is due in a swing; the covariance, bias
and stance are still the last navigated sample's). Without it a running stride's output would
stand still for the rest of its swing: 0.1 -> 0.9 m RMSE over all rows of a simulated clipped run
(`bench/sim_touchdown_fit.py`). When the fit releases the samples, the outputs move to the fitted
track.
"""

from __future__ import annotations

import gc
import math
from dataclasses import dataclass, field, fields

import numpy as np

from zupt_ros.core import analytic, analytic_bridge, kernel
from zupt_ros.core.alignment import Aligner
from zupt_ros.core.clip_repair import PeakRepair
from zupt_ros.core.config import NavConfig
from zupt_ros.core.detectors import StreamingDetector
from zupt_ros.core.ekf import MAX_STRIDE_S, ZuptEkf, quaternion_to_dcm_tuple, relevel_quaternion
from zupt_ros.core.gait import GaitEstimator
from zupt_ros.core.input_gate import (
    CEILING_REFUTED,
    FLAT_SLACK,
    INTERLEAVE_BLOCK,
    JUMP_MIN_S,
    RATE_ESTIMATE_SAMPLES,
    RATE_LIMITS_HZ,
    REJECTION_REASONS,
    InputGate,
    estimate_rate_hz,
    plausible_rate_hz,
)
from zupt_ros.core.kalman import ATT, BA, BG, POS, VEL
from zupt_ros.core.path_bound import PathBound, path_sigmas_m
from zupt_ros.core.so3 import dcm_to_quaternion, euler_to_dcm
from zupt_ros.core.units import STANDARD_GRAVITY_M_S2

__all__ = ["REJECTION_REASONS", "NavResult", "NavState", "Navigator", "RateUnknownError"]
_ZERO3 = (0.0, 0.0, 0.0)
#: Samples released at once by `PeakRepair` (a hold, a swing waiting for its touchdown fit)
#: from which `Navigator.run` navigates them with the kernel: its set-up costs a few Python steps.
_RELEASED_KERNEL_MIN = 8
_COV_FLUSH_ROWS = 2048  # Python-loop rows held before they are copied into `run`'s output
_SIGMA_CHUNK_ROWS = 65536  # rows per vectorised step of `Navigator._sigmas_batch`
# The attributes whose values live in the compiled per-sample stream (`kernel.Stream`) while
# `Navigator.feed` takes it: held out of the instance meanwhile (`Navigator._fast_stash`), so
# that any read of one brings them back first (`Navigator.__getattr__`).
_FAST_STASHED = ("ekf", "gait", "repair", "_detector", "_t_last", "_steps", "_stance", "_tilt",
                 "tilt_rejections", "kernel_samples")
_FAST_BACKEND = kernel.STREAM_BACKEND == "c"


class RateUnknownError(ValueError):
    """`Navigator.run` without a rate was given a first chunk whose stamps give no plausible
    sample rate (raised before any sample is consumed)."""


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


_LAZY_FIELDS = frozenset(("position_m", "velocity_mps", "covariance", "sigma_par_m",
                          "sigma_perp_m", "sigma_par_analytic_m", "sigma_perp_analytic_m"))


class _StreamState(NavState):
    """The `NavState` of a sample of `Navigator`'s compiled stream (`Navigator._fast_state`):
    the arrays and the sigmas are made when first read, from the copies of the position,
    velocity and covariance (``_src``: `_kernel.Stream.snapshot`'s bytearrays), the gait
    estimate and the path bound's accumulators taken at the sample (the same numbers as
    `Navigator._state`)."""

    def __getattr__(self, name):
        d = self.__dict__
        src = d.get("_src")
        if src is None or name not in _LAZY_FIELDS:
            raise AttributeError(f"'NavState' object has no attribute {name!r}")
        pv, cov, (direction, k, consts, buf, rows, n) = src
        both = np.frombuffer(pv)
        d["position_m"], d["velocity_mps"] = both[:3], both[3:]
        d["covariance"] = np.frombuffer(cov).reshape(n, n)
        (d["sigma_par_m"], d["sigma_perp_m"], d["sigma_par_analytic_m"],
         d["sigma_perp_analytic_m"]) = kernel.state_sigmas(pv, cov, d["t_s"], consts, *direction,
                                                           k, buf, rows - 1)  # `_sigmas`
        del d["_src"]
        return d[name]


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

    def row_state(self, k: int) -> NavState:
        """Row ``k`` as a `NavState` (the arrays are views; needs the full ``covariance``,
        i.e. ``keep_full_covariance``, as `Navigator.navigate_queued` keeps it)."""
        return NavState(
            t_s=float(self.t_s[k]), accepted=bool(self.accepted[k]), rejection=None,
            aligned=bool(self.aligned[k]), stance=bool(self.stance[k]),
            position_m=self.position[k], velocity_mps=self.velocity[k],
            attitude_q=tuple(self.attitude[k].tolist()), covariance=self.covariance[k],
            sigma_par_m=float(self.sigma_par[k]), sigma_perp_m=float(self.sigma_perp[k]),
            sigma_par_analytic_m=float(self.sigma_par_analytic[k]),
            sigma_perp_analytic_m=float(self.sigma_perp_analytic[k]),
            walking_direction_ne=tuple(self.walking_direction_ne[k].tolist()),
            gyro_bias_rad_s=tuple(self.gyro_bias[k].tolist()))


class Navigator:
    """Streaming ZUPT navigation. ``push`` one sample, or ``run`` whole arrays.

    ``gate``: the `InputGate` to use (a ROS adapter that applies the header rules first passes
    its own, whose counters outlive the navigator); default a new one from ``cfg.imu``.
    """

    def __init__(self, cfg: NavConfig | None = None, rate_hz: float | None = None,
                 gate: InputGate | None = None):
        owner = None if gate is None else getattr(gate, "_stream_navigator", None)
        if owner is not None:  # the gate's learnt ceilings back from the stream holding them
            owner._fast_leave()
        self._fast = None  # the compiled per-sample stream (`kernel.Stream`) while in use
        self._fast_c = None  # its `_kernel.Stream`
        self._fast_stash = {}  # the `_FAST_STASHED` attributes meanwhile
        self._fast_ctx = None  # what its states' sigmas need (`_fast_context`)
        self.cfg = cfg or NavConfig()
        self._rate_hint_user = rate_hz  # as given; `run` may infer `_rate_hint` from stamps
        self._rate_hint = rate_hz
        self._gate_given = gate
        self.gate = gate if gate is not None else InputGate(self.cfg.imu)
        self.gate.reset_on_time_jump = self.cfg.input.reset_on_time_jump
        if rate_hz:
            self.gate.reference_rate_hz = float(rate_hz)
        self.gaps = 0
        self.realignments = 0
        self.jump_resets = 0  # re-initialisations at confirmed backward time jumps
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
                c.zupt.stance_velocity_sigma_mps if c.filter.states == 15 else 0.0),
            innovation_gate=c.zupt.innovation_gate if c.filter.states == 15 else 0.0,
            roll_lever_sigma_m=c.zupt.roll_lever_sigma_m if c.filter.states == 15 else 0.0)
        self.repair = PeakRepair(c.filter.clip_repair_max_s, c.filter.clip_excess_rate_rad_s,
                                 c.filter.clip_fit_rate_sigma_rad_s,
                                 c.filter.clip_touchdown_max_s, c.detector.window_s,
                                 c.filter.clip_fit_velocity_sigma_mps)
        self.repair.solver = self._strapdown_velocities
        self.gait = GaitEstimator()
        self.path_bound = PathBound()  # started at the first alignment
        self._footfalls_seen = 0
        self._max_gap_s, self._zaru = c.input.max_gap_s, c.zupt.zaru  # read once per sample
        # The tilt test of a stance sample (`_step`): cos of zupt.max_tilt_change_deg (-2: off)
        # and its state: the body vertical (C_bn^T e_down) at the last ZUPT, its time (-inf:
        # none yet), the stance samples of the footfall that set it, the samples refused in the
        # current stance, and whether the current stance set it (1.0) or not (0.0).
        tilt = c.zupt.max_tilt_change_deg
        self._tilt_cos_min = math.cos(math.radians(tilt)) if tilt > 0.0 else -2.0
        self._tilt_ref_max_s = c.zupt.tilt_reference_max_s
        self._tilt = (0.0, 0.0, 1.0, -math.inf, 0.0, 0.0, 0.0)
        self.tilt_rejections = 0  # stance samples given no ZUPT by the tilt test
        self._gap_from_t = None  # time of the last navigated sample before a pending gap
        self.degraded = False  # a gap's unknown motion, until the next stance after it
        self._degraded_swing = False  # a swing seen since the re-alignment after the gap
        self._detector = None  # built at the first samples, once the rate is known
        self._detector_params = None
        self._t_last = None
        self._steps = 0  # accepted samples navigated by this navigator
        self.kernel_samples = 0  # of them, navigated by the compiled kernel (`kernel`)
        self._aligned = False
        self._nav_start_t = None
        self.aligner = Aligner(c.alignment.rest_s, c.alignment.min_rest_s,
                               (c.alignment.gravity_min_m_s2, c.alignment.gravity_max_m_s2))
        self._position_keep = np.zeros(3)
        self._yaw_keep = c.alignment.initial_yaw_ned_rad
        self._last_state = None
        self._last_state_steps = -1
        #: the strapdown through the rows waiting for the touchdown fit (`_follow_waiting`):
        #: [the waiting list, rows covered, time of the last (s), `ZuptEkf.strapdown_start`
        #: state, still following], or None
        self._provisional = None
        self._stance = False
        self.gravity_m_s2 = c.filter.gravity_m_s2 or float("nan")
        self._gait_version_seen = 0
        self._gait_rate_hz = float("nan")  # sample rate when the gait estimate last changed
        self._queued = []  # `queue`d samples: (t, gyro, accel, clipped gyro axes or None)
        self._queued_parts = []  # rows navigated at a restart, for `navigate_queued`

    # -- public API ---------------------------------------------------------------------------
    @property
    def aligned(self) -> bool:
        return self._aligned

    @property
    def rejections(self) -> dict:
        """Rejected samples per reason (`REJECTION_REASONS`), the gate's counters."""
        return self.gate.rejections

    @property
    def time_jumps(self) -> int:
        """Confirmed time jumps of the input (the gate's counter, either direction)."""
        return self.gate.time_jumps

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
        if self._fast is not None:
            return self._fast_state()
        # A sample held by `PeakRepair` comes out later: this is the last navigated one's state.
        return self._state(self._t_last if self._t_last is not None else float(t_s))

    def feed(self, t_s: float, gyro_rad_s, accel_m_s2, stance_velocity_mps=None,
             stance: bool | None = None) -> str | None:
        """`push` without building the `NavState`: returns None if the sample was accepted,
        else the rejection reason. `state` gives the state after the last accepted sample, when
        it is wanted (the ROS node publishes a fraction of the samples). A sample off the time
        line is ``time_outlier`` here even when a forward time jump confirmed later makes the
        gate accept it: it is navigated then, before the confirming one (`InputGate`).

        An ordinary sample (in order, finite, unclipped, aligned navigation) goes through the
        compiled per-sample stream where built (`kernel.Stream`, the same numbers as the Python
        step); the others, and everything on the Python backend, through the Python code."""
        fast = self._fast_c
        if fast is not None:
            if stance_velocity_mps is None and stance is None:
                code = fast.feed(t_s, gyro_rad_s, accel_m_s2)
                if code == 0:
                    return None
                return self._fast_feed(code, t_s, gyro_rad_s, accel_m_s2)
            self._fast_leave()
        reason, t, gyro, accel = self._checked(t_s, gyro_rad_s, accel_m_s2)
        if reason is not None:
            return reason
        self._feed_checked(t, gyro, accel, stance_velocity_mps, stance)
        if _FAST_BACKEND and stance_velocity_mps is None and stance is None:
            self._fast_enter()
        return None

    def _feed_checked(self, t, gyro, accel, stance_velocity_mps, stance) -> None:
        """`feed` after the gate accepted the sample."""
        gate = self.gate
        if gate.rebased or gate.jump == "back":
            t = self._restart_for_gate(t)
        clip = gate.last_clip_gyro
        # A forward jump: the samples held until it was confirmed go first (`InputGate`).
        for t_k, _, gyro_k, accel_k, clip_k in gate.replayed:
            self._navigate(t_k, gyro_k, accel_k, None, None, clip_k)
        self._navigate(t, gyro, accel, stance_velocity_mps, stance, clip)

    def _checked(self, t_s, gyro_rad_s, accel_m_s2):
        """One sample through the gate's rules (`InputGate.check`): (rejection reason or None,
        t s, gyro rad/s, accel m/s^2 as tuples of floats)."""
        gyro, accel = _vector3(gyro_rad_s, "gyro_rad_s"), _vector3(accel_m_s2, "accel_m_s2")
        t = float(t_s)
        self._gate_back()
        return self.gate.check(t, gyro, accel), t, gyro, accel

    def _gate_back(self) -> None:
        """Before the gate's rules run in Python: another navigator's stream on this gate hands
        back the learnt gyro ceilings and last |gyro| it holds (`_fast_leave`)."""
        owner = getattr(self.gate, "_stream_navigator", None)
        if owner is not None and owner is not self:
            owner._fast_leave()

    def _restart_for_gate(self, t: float) -> float:
        """Restart the navigation at the sample the gate just accepted at ``t``: its epoch moved
        there (a bogus first stamp left behind: the sample's time becomes the gate's) or it
        confirmed a backward time jump. Returns the sample's time."""
        gate = self.gate
        if gate.rebased:
            self._restart_navigation(count=gate.jump == "back")
            return gate.t_last_s
        self._restart_navigation()
        return t

    def feed_admitted(self, t_s: float, gyro_rad_s, accel_m_s2, stance_velocity_mps=None,
                      stance: bool | None = None, clipped_gyro_axes=None) -> None:
        """Navigate a sample that has passed this navigator's gate already (`InputGate.check`;
        the ROS node holds samples so until the rate is known). ``clipped_gyro_axes``: the
        gate's clip flags of that sample."""
        self._navigate(float(t_s), _vector3(gyro_rad_s, "gyro_rad_s"),
                       _vector3(accel_m_s2, "accel_m_s2"), stance_velocity_mps, stance,
                       clipped_gyro_axes)

    def queue(self, t_s: float, gyro_rad_s, accel_m_s2) -> str | None:
        """`feed` with the navigation deferred to `navigate_queued` (the ROS node's drained
        messages): the gate's rules now, returning None or the rejection reason as `feed` does;
        an accepted sample is queued. A sample that restarts the navigation (a confirmed
        backward time jump, a moved epoch) first navigates the samples queued before it."""
        self._fast_leave()  # the gate's ceilings back from the compiled stream
        reason, t, gyro, accel = self._checked(t_s, gyro_rad_s, accel_m_s2)
        if reason is not None:
            return reason
        gate = self.gate
        if gate.rebased or gate.jump == "back":
            parts = self._queued_parts
            if self._queued:
                parts.append(self._navigate_queue())
            t = self._restart_for_gate(t)
            self._queued_parts = parts  # the restart re-initialised them
        # A forward jump: the samples held until it was confirmed go first (`InputGate`).
        self._queued.extend((t_k, gyro_k, accel_k, clip_k)
                            for t_k, _, gyro_k, accel_k, clip_k in gate.replayed)
        self._queued.append((t, gyro, accel, gate.last_clip_gyro))
        return None

    def navigate_queued(self) -> NavResult | None:
        """Navigate the samples `queue`d since the last call, in one batch: `run`'s path after
        the gate (vectorised detector, the compiled kernel, `_sigmas_batch`), continuing the
        stream. One row per queued sample, in order, with the full covariance (``covariance``):
        the states `feed` one by one would give, to rounding. None if nothing was queued."""
        parts, self._queued_parts = self._queued_parts, []
        if self._queued:
            parts.append(self._navigate_queue())
        if not parts:
            return None
        return parts[0] if len(parts) == 1 else _concatenate(parts)

    def _navigate_queue(self) -> NavResult:
        queued, self._queued = self._queued, []
        if self._rate_hint is None:
            raise ValueError("Navigator.navigate_queued needs the sample rate: "
                             "Navigator(cfg, rate_hz=...)")
        n = len(queued)
        t = np.array([q[0] for q in queued])
        gyro, accel = np.array([q[1] for q in queued]), np.array([q[2] for q in queued])
        clip = np.zeros((n, 3), dtype=bool)
        for k, q in enumerate(queued):
            if q[3] is not None:
                clip[k] = q[3]
        return self._run_admitted(t, gyro, accel, np.ones(n, dtype=bool), clip, None, None,
                                  True)

    def _navigate(self, t, gyro, accel, stance_velocity_mps, stance, clipped_gyro_axes):
        if self._detector is None:
            rate = self._rate_hint
            if rate is None:
                raise ValueError("Navigator.push needs the sample rate: "
                                 "Navigator(cfg, rate_hz=...)")
            self._detector_params = self.detector_params(rate)
            self._detector = StreamingDetector(self._detector_params)
            self.gate.reference_rate_hz = float(rate)
        decision = self._detector.update(gyro, accel)
        if stance is not None:
            decision = bool(stance)
        self._navigate_decided(t, gyro, accel, decision, stance_velocity_mps, clipped_gyro_axes)

    def _navigate_decided(self, t, gyro, accel, decision, stance_velocity_mps,
                          clipped_gyro_axes) -> None:
        """`_navigate` after the detector's (or the caller's) stance ``decision``."""
        if stance_velocity_mps is not None:
            stance_velocity_mps = [float(c) for c in stance_velocity_mps]
        repair = self.repair
        if clipped_gyro_axes is None and not repair.held:
            repair.history.append((t, gyro, None))
            self._step(t, gyro, accel, decision, stance_velocity_mps, None)
        else:
            samples = repair.add(t, gyro, accel, decision, stance_velocity_mps,
                                 clipped_gyro_axes)
            if len(samples) >= _RELEASED_KERNEL_MIN and kernel.BACKEND == "c":
                self._step_released(samples, kernel.params(
                    self.ekf, self._max_gap_s, self._zaru, self._tilt_cos_min,
                    self._tilt_ref_max_s))
            else:
                for sample in samples:
                    self._step(*sample)
        if self.gait.version != self._gait_version_seen:
            self._note_gait()

    def state(self) -> NavState | None:
        """The state after the last accepted sample (None before any)."""
        if self._fast is not None:
            return self._fast_state()
        if self._t_last is None:
            return None
        self._follow_waiting()
        if self._last_state is not None and self._last_state_steps == self._state_key():
            return self._last_state
        return self._state(self._t_last)

    @property
    def stance(self) -> bool:
        """The stance decision of the last accepted sample."""
        if self._fast is not None:
            return self._fast.stance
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
        if self._detector is None and self._rate_hint is None:
            self._check_rate_inferable(t, gyro, accel, header_codes)
        # 1. The input gate (time order depends on the last accepted sample: sequential).
        self._gate_back()
        ok, _, clip_gyro = self.gate.check_batch(t, gyro, accel, header_codes)
        if self.gate.rebased_t is not None:  # the epoch moved (a bogus first stamp)
            t = self.gate.rebased_t
        if self._detector is None and self._rate_hint is None and ok.any():
            rate = estimate_rate_hz(t[ok][:RATE_ESTIMATE_SAMPLES])
            if plausible_rate_hz(rate):
                self._rate_hint = rate
            else:
                # The gate accepted fewer or other rows than the pre-check saw: unusable
                # without a rate (as the node's held samples).
                self.gate.discard_accepted("rate_unknown", int(ok.sum()))
                ok = np.zeros(n, dtype=bool)
                clip_gyro = np.zeros((n, 3), dtype=bool)
        jumps = self.gate.jump_rows
        back = {k for k, way in jumps if way == "back"}
        resets = sorted(back | set(self.gate.rebase_rows)) if ok.any() else []
        # A jump confirmed here: the samples an earlier chunk held (returned rejected there)
        # start its new line (`InputGate.replayed`): navigated first, as `feed` does, or after
        # the restart at its first row.
        replayed = self.gate.replayed
        replay_at = jumps[0][0] if replayed and jumps[0][0] in resets else None
        if replay_at is None:
            self._navigate_replayed(replayed)
        if not resets:
            return self._run_admitted(t, gyro, accel, ok, clip_gyro, stance, svel,
                                      keep_full_covariance)
        # A confirmed backward time jump, or a moved epoch: the navigation restarts at that row.
        edges = [0, *resets, n]
        parts = []
        for i, (a, b) in enumerate(zip(edges[:-1], edges[1:], strict=True)):
            if i > 0:  # (a row 0 too: the line may have started with samples held earlier)
                self._restart_navigation(count=a in back)
                if a == replay_at:
                    self._navigate_replayed(replayed)
            if b == a:
                continue
            parts.append(self._run_admitted(
                t[a:b], gyro[a:b], accel[a:b], ok[a:b], clip_gyro[a:b],
                None if stance is None else np.asarray(stance, dtype=bool).reshape(n)[a:b],
                None if svel is None else svel[a:b], keep_full_covariance))
        return _concatenate(parts)

    def _navigate_replayed(self, replayed) -> None:
        """Navigate the held samples a jump accepted (`InputGate.replayed`), in order."""
        for t_k, _, gyro_k, accel_k, clip_k in replayed:
            self._navigate(float(t_k), gyro_k, accel_k, None, None, clip_k)

    def _check_rate_inferable(self, t, gyro, accel, header_codes) -> None:
        """Before the first samples are consumed without a given rate: RateUnknownError if the
        rows the gate could accept give no plausible rate (`estimate_rate_hz`)."""
        usable = np.isfinite(t) & np.isfinite(gyro).all(axis=1) & np.isfinite(accel).all(axis=1)
        if header_codes is not None:
            usable &= np.asarray(header_codes).reshape(-1) == 0
        times = t[usable]
        if times.size == 0:
            return  # nothing can be accepted: no rate needed yet
        rate = estimate_rate_hz(times[:RATE_ESTIMATE_SAMPLES])
        if not plausible_rate_hz(rate):
            lo, hi = RATE_LIMITS_HZ
            raise RateUnknownError(
                f"cannot infer the sample rate: {times.size} usable sample(s) in the first "
                f"chunk give {rate:.3g} Hz (plausible: {lo:g} to {hi:g} Hz); pass rate_hz or a "
                "longer first chunk")

    def _run_admitted(self, t, gyro, accel, ok, clip_gyro, stance, svel,
                      keep_full_covariance) -> NavResult:
        """`run` after the gate: detection and the filter on the rows ``ok``."""
        n = t.shape[0]
        # 2. Stance detection on the accepted samples, vectorised, continuing the stream.
        decisions = np.zeros(n, dtype=bool)
        idx = np.flatnonzero(ok)
        if idx.size:
            if self._detector is None:  # the rate is known here (given, or inferred by run)
                rate = self._rate_hint
                self._detector_params = self.detector_params(rate)
                self._detector = StreamingDetector(self._detector_params)
                self.gate.reference_rate_hz = float(rate)
            decisions[idx], _ = self._detector.update_batch(gyro[idx], accel[idx])
        del idx
        if stance is not None:
            decisions = np.asarray(stance, dtype=bool).reshape(n) & ok
        # Clock and stance of a rejected row are those of the last accepted sample (rows whose
        # sample is held by `PeakRepair` are patched after the loop).
        last_ok = np.maximum.accumulate(np.where(ok, np.arange(n), -1))
        t_eval = np.where(last_ok >= 0, t[np.maximum(last_ok, 0)],
                          np.nan if self._t_last is None else self._t_last)
        out_stance = np.where(last_ok >= 0, decisions[np.maximum(last_ok, 0)], self._stance)
        del last_ok

        # 3. The filter, one sample at a time: the compiled kernel (`kernel`) for runs of
        # aligned rows, the Python step (the same as `push`'s) for the others, or for all rows
        # on the Python backend. Outputs are written in place into their final arrays.
        out = _RunOutputs(n, self.cfg.filter.states, keep_full_covariance)
        gait = self.gait
        snapshots = {gait.version: self._gait_tuple()}
        use_kernel, par = kernel.BACKEND == "c", None
        lagging = []  # (row, time, stance) of the last navigated sample while samples are held
        # The loop makes only acyclic objects (floats, tuples, arrays), hundreds of thousands of
        # them in a long chunk: the cyclic garbage collector is paused meanwhile (~4 % faster).
        gc_was_enabled = gc.isenabled()
        gc.disable()
        try:
            if use_kernel:
                c_rows = (np.ascontiguousarray(t), np.ascontiguousarray(gyro),
                          np.ascontiguousarray(accel), np.ascontiguousarray(ok),
                          np.ascontiguousarray(decisions),
                          clip_gyro[:, 0] | clip_gyro[:, 1] | clip_gyro[:, 2])
                c_svel = None if svel is None else np.ascontiguousarray(svel)
                par = kernel.params(self.ekf, self._max_gap_s, self._zaru, self._tilt_cos_min,
                                    self._tilt_ref_max_s)
            k = 0
            while k < n:
                k = self._python_rows(k, t, gyro, accel, ok, decisions, svel, clip_gyro, out,
                                      snapshots, lagging, use_kernel, par)
                if use_kernel and k < n:
                    k = self._kernel_rows(k, c_rows, par, out, snapshots, c_svel)
        finally:
            if gc_was_enabled:
                gc.enable()
        for k, t_nav, stance_nav in lagging:
            t_eval[k] = np.nan if t_nav is None else t_nav
            out_stance[k] = stance_nav
        nav_start_t = math.nan if self._nav_start_t is None else self._nav_start_t
        # A rejected row repeats the last state: its sigmas are those at the last accepted time.
        sig, direction = self._sigmas_batch(t_eval, out.aligned, out.pcov, nav_start_t,
                                            out.gait, snapshots, out.pos, out.foot)
        del t_eval
        res = NavResult(
            t_s=t, position=out.pos, velocity=out.vel, attitude=out.q,
            position_covariance=out.pcov, velocity_covariance=out.vcov,
            attitude_covariance=out.acov, stance=out_stance, aligned=out.aligned,
            accepted=ok,
            sigma_par=sig[0], sigma_perp=sig[1], sigma_par_analytic=sig[2],
            sigma_perp_analytic=sig[3], walking_direction_ne=direction,
            gyro_bias=out.bias, clipped_gyro=clip_gyro,
            rejections=dict(self.rejections), clipped=dict(self.clipped))
        if out.cov is not None:
            res.covariance = out.cov
        return res

    def _python_rows(self, k0, t, gyro, accel, ok, decisions, svel, clip_gyro, out, snapshots,
                     lagging, use_kernel, par=None) -> int:
        """Rows from ``k0`` through the Python step (`_step`, via `PeakRepair`); with
        ``use_kernel``, only until a row after which the kernel can take over (aligned, nothing
        held, not degraded), and the samples `PeakRepair` releases in a batch go through
        `_step_released` (kernel parameters ``par``). Returns the next row to do. Python floats
        are converted in short chunks (the per-sample scalar arithmetic is several times faster
        on them)."""
        n = t.shape[0]
        ekf, step, repair, gait = self.ekf, self._step, self.repair, self.gait
        released = self._step_released if use_kernel else None
        # the rows waiting for the touchdown fit may have been released since it last followed
        # them (`feed`, the samples a time jump replayed): the outputs below read it
        self._follow_waiting()
        history = repair.history
        size = 16 if use_kernel else 4096
        a = k0
        while a < n:
            b = min(n, a + size)
            size = min(4 * size, 4096)
            svel_list = [None] * (b - a) if svel is None else svel[a:b].tolist()
            clip_list = [None] * (b - a)
            for j in np.flatnonzero(clip_gyro[a:b].any(axis=1)).tolist():
                clip_list[j] = tuple(clip_gyro[a + j].tolist())
            for k, ok_k, t_k, gyro_k, accel_k, stance_k, svel_k, clip_k in zip(
                    range(a, b), ok[a:b].tolist(), t[a:b].tolist(), gyro[a:b].tolist(),
                    accel[a:b].tolist(), decisions[a:b].tolist(), svel_list, clip_list,
                    strict=True):
                if ok_k:
                    if clip_k is None and not repair.held:
                        history.append((t_k, gyro_k, None))
                        step(t_k, gyro_k, accel_k, stance_k, svel_k, None)
                    else:
                        samples = repair.add(t_k, gyro_k, accel_k, stance_k, svel_k, clip_k)
                        if released is not None and len(samples) >= _RELEASED_KERNEL_MIN:
                            released(samples, par)
                        else:
                            for sample in samples:
                                step(*sample)
                        self._follow_waiting()
                    if gait.version != self._gait_version_seen:
                        self._note_gait()
                        snapshots.setdefault(gait.version, self._gait_tuple())
                prov = self._provisional
                if repair.held:  # the row's state is the last navigated sample's (or later:
                    # the strapdown's through the rows waiting for the touchdown fit)
                    lagging.append((k, prov[2] if prov is not None and prov[1] else
                                    self._t_last, self._stance))
                if prov is not None and prov[1]:
                    q_p, _, _, v_p, p_p = prov[3]
                    out.add(k, p_p, v_p, q_p, ekf.bg, ekf.cov, True, gait.version,
                            self._footfalls_seen)
                elif self._aligned:
                    out.add(k, ekf.pos, ekf.vel, ekf.q, ekf.bg, ekf.cov, True, gait.version,
                            self._footfalls_seen)
                else:
                    out.add(k, self._position_keep, _ZERO3, ekf.q, ekf.bg, ekf.cov, False,
                            gait.version, self._footfalls_seen)
                if use_kernel and self._aligned and not repair.held and not self.degraded:
                    out.flush()
                    return k + 1
            a = b
        out.flush()
        return n

    def _step_released(self, samples, par) -> None:
        """`_step` on each of the ``samples`` `PeakRepair` released at once (a clip's hold, a
        swing waiting for its touchdown fit), but runs of at least `_RELEASED_KERNEL_MIN`
        plain ones (no rotation noise, no stance velocity) while navigating (aligned, not
        degraded) go through the compiled kernel (`_kernel_samples`; the same numbers to
        rounding, kernel.py)."""
        step, i, n = self._step, 0, len(samples)
        while i < n:
            j = i
            if self._aligned and not self.degraded and self._t_last is not None:
                while j < n and samples[j][5] is None and samples[j][4] is None:
                    j += 1
            done = self._kernel_samples(samples[i:j], par) if j - i >= _RELEASED_KERNEL_MIN else 0
            if done == 0:
                step(*samples[i])
                done = 1
            i += done

    def _kernel_samples(self, samples, par) -> int:
        """Navigate released ``samples`` (t, gyro, accel, stance, None, None) with the kernel
        (`kernel.run_rows`: it stops at a gap or a ZUPT above the innovation gate, which
        `_step` then takes); the gait and the path bound follow as `_step` makes them. Their
        rows' outputs are not the kernel's to write (rows whose samples were held are written
        as the last navigated sample's, `_run_admitted`). Returns the samples done."""
        m = len(samples)
        t = np.array([s[0] for s in samples], dtype=float)
        gyro = np.array([s[1] for s in samples], dtype=float)
        accel = np.array([s[2] for s in samples], dtype=float)
        stance = np.array([s[3] for s in samples], dtype=bool)
        rows = (t, gyro, accel, np.ones(m, dtype=bool), stance, np.zeros(m, dtype=bool))
        pos = np.empty((m, 3))
        outs = (pos, np.empty((m, 3)), np.empty((m, 4)), np.empty((m, 3)),
                *(np.empty((m, 3, 3)) for _ in range(3)), None)
        end, t_last, stance_last, steps, tilt, tilt_rejected = kernel.run_rows(
            self.ekf, par, self._t_last, self._stance, rows, 0, m, outs, self._tilt)
        if end == 0:
            return 0
        self._tilt, self.tilt_rejections = tilt, self.tilt_rejections + tilt_rejected
        self._t_last, self._stance = t_last, stance_last
        self._steps += steps
        self.kernel_samples += steps
        gait = self.gait
        for _ in gait.update_run(t[:end], stance[:end], pos[:end, 0], pos[:end, 1]):
            if gait.footfalls != self._footfalls_seen:
                self._footfalls_seen = gait.footfalls
                self.path_bound.add_footfall(*gait.last_footfall)
        return end

    def _kernel_rows(self, k0, c_rows, par, out, snapshots, svel=None) -> int:
        """Rows from ``k0`` through the compiled kernel (`kernel.run_rows`) until a clipped
        accepted row, a gap, a ZUPT above the innovation gate (or one with a non-zero stance
        velocity ``svel`` in the invariant formulation) or the end; then the gait
        estimate and the path bound follow the navigated rows (`GaitEstimator.update_run`, the
        same calls as `_step` makes). Returns the next row to do (``k0`` if the kernel could not
        take it)."""
        t, gyro, _, ok, decisions, _ = c_rows
        n = t.shape[0]
        end, t_last, stance, steps, tilt, tilt_rejected = kernel.run_rows(
            self.ekf, par, self._t_last, self._stance, c_rows, k0, n, out.kernel_outputs(),
            self._tilt, svel)
        if end == k0:
            return k0
        self._tilt, self.tilt_rejections = tilt, self.tilt_rejections + tilt_rejected
        self._t_last, self._stance = t_last, stance
        self._steps += steps
        self.kernel_samples += steps
        out.aligned[k0:end] = True
        acc = k0 + np.flatnonzero(ok[k0:end])
        history = self.repair.history
        for r in acc[-history.maxlen:].tolist():
            history.append((float(t[r]), gyro[r].tolist(), None))
        gait = self.gait
        version, feet = gait.version, self._footfalls_seen
        cuts, versions, footfalls = [], [version], [feet]  # from row acc[cut] on: new values
        for j in gait.update_run(t[acc], decisions[acc], out.pos[acc, 0], out.pos[acc, 1]):
            if gait.footfalls != self._footfalls_seen:
                self._footfalls_seen = gait.footfalls
                self.path_bound.add_footfall(*gait.last_footfall)
            if gait.version != self._gait_version_seen:
                self._note_gait()
                snapshots.setdefault(gait.version, self._gait_tuple())
            if gait.version != version or self._footfalls_seen != feet:
                version, feet = gait.version, self._footfalls_seen
                cuts.append(j)
                versions.append(version)
                footfalls.append(feet)
        counts = np.diff([k0, *acc[cuts].tolist(), end])
        out.gait[k0:end] = np.repeat(versions, counts)
        out.foot[k0:end] = np.repeat(footfalls, counts)
        return end

    def _restart_navigation(self, count: bool = True) -> None:
        """Re-initialise after a confirmed backward time jump (counted in ``jump_resets`` if
        ``count``) or a moved epoch (`InputGate` rebase): as `reset`, but the gate keeps its
        new time line, and the counters and the sample rate in use are kept."""
        gate, given, rate = self.gate, self._gate_given, self._rate_hint
        counts = (self.gaps, self.realignments, self.jump_resets + bool(count))
        self.__init__(self.cfg, self._rate_hint_user, gate)
        self._gate_given, self._rate_hint = given, rate
        self.gaps, self.realignments, self.jump_resets = counts
        if rate:
            gate.reference_rate_hz = float(rate)

    def reset(self) -> None:
        """Re-initialise: navigation restarts at the next rest from the origin. A gate given at
        construction is kept (`InputGate.restart`: counters continue), else a new one is made."""
        self._fast_leave()
        gate = self._gate_given
        if gate is not None:
            gate.configure(self.cfg.imu)
            gate.restart()
        self.__init__(self.cfg, self._rate_hint_user, gate)

    # -- the compiled per-sample stream (`kernel.Stream`) -------------------------------------
    def sync(self) -> None:
        """Hand what the compiled per-sample stream holds (`feed`) back to the Python objects:
        the filter, detector, gait, clip repair and the gate's learnt gyro ceilings
        (``gate.ceilings``, which the stream keeps while it navigates). Any other call of the
        navigator does it when needed; the next `feed` takes the stream again."""
        self._fast_leave()

    def __getstate__(self) -> dict:
        """Pickling and `copy`: the compiled stream (not picklable, and not to be shared by a
        copy) hands its state back first (`sync`); a copy takes a stream of its own at its
        next `feed`."""
        self._fast_leave()
        return self.__dict__.copy()

    def __getattr__(self, name):
        """A `_FAST_STASHED` attribute read while the compiled stream holds its value: the
        Python objects are brought up to date first (for ``gait`` only its counts, the stream
        going on; any other leaves the stream, `_fast_leave`)."""
        stash = self.__dict__.get("_fast_stash")
        if stash and name in stash:
            if name == "gait":
                self._fast.take_gait_counts(stash["gait"])
                return stash["gait"]
            self._fast_leave()
            return self.__dict__[name]
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def _block_next(self) -> float:
        """The gate's accepted count at which `InputGate._end_block` runs next."""
        mark = self.gate._block_mark
        return -math.inf if mark is None else mark[0] + INTERLEAVE_BLOCK

    def _fast_enter(self) -> None:
        """Take the compiled stream (`kernel.Stream`) from the next sample on, if the
        navigation is in the state it handles: aligned, not degraded, nothing held by
        `PeakRepair`, the footfall detector, the gate's last verdict an ordinary acceptance."""
        d = self.__dict__
        det = d.get("_detector")
        if (self._fast is not None or det is None or det.footfall is None or not self._aligned
                or self.degraded or self.repair.held or self._t_last is None):
            return
        gate = self.gate
        if (gate.t_last_s is None or gate.jump is not None or gate.rebased or gate.replayed
                or gate.last_clip_gyro is not None):
            return
        ekf = self.ekf
        par = kernel.params(ekf, self._max_gap_s, self._zaru, self._tilt_cos_min,
                            self._tilt_ref_max_s)
        fast = kernel.Stream(ekf, par, self._t_last, self._stance, self._tilt, det, gate,
                             self.gait, JUMP_MIN_S, self._block_next(), CEILING_REFUTED,
                             FLAT_SLACK)
        # the gate's learnt ceilings are the stream's now: a navigator built on this gate, or
        # this one re-initialised, first hands them back (`__init__`)
        gate._stream_navigator = self
        self._fast_stash = {name: d.pop(name) for name in _FAST_STASHED}
        self._fast, self._fast_c, self._fast_ctx = fast, fast.c, None

    def _fast_sync(self) -> None:
        """Bring the stashed filter state and counters up to date (the stream goes on)."""
        fast, st = self._fast, self._fast_stash
        t_last, stance, steps, refused, tilt = fast.sync_filter(st["ekf"])
        st["_t_last"], st["_stance"], st["_tilt"] = t_last, stance, tilt
        st["_steps"] += steps
        st["kernel_samples"] += steps
        st["tilt_rejections"] += refused
        fast.take_gait_counts(st["gait"])

    def _fast_leave(self, gate_current: bool = False) -> None:
        """Leave the compiled stream: the Python objects, brought up to date, take over (the
        gate's learnt gyro ceilings too, unless ``gate_current``: Python has them already)."""
        if self._fast is None:
            return
        self._fast_sync()
        fast, st, gate = self._fast, self._fast_stash, self.gate
        fast.restore_detector(st["_detector"])
        if not gate_current:
            fast.restore_gate(gate)
        if getattr(gate, "_stream_navigator", None) is self:
            gate._stream_navigator = None
        st["repair"].history.extend(fast.history())
        self._fast = self._fast_c = None
        self._fast_stash = {}
        self.__dict__.update(st)

    def _fast_state(self) -> NavState:
        """`state` while the stream is in use (a `_StreamState`; the stream goes on)."""
        ctx = self._fast_ctx
        if ctx is None:
            ctx = self._fast_context()
        steps, d = self._fast_c.snapshot(ctx[0], ctx)
        steps += self._fast_stash["_steps"]
        last = self._last_state
        if last is not None and self._last_state_steps == steps:
            return last
        st = _StreamState.__new__(_StreamState)
        st.__dict__ = d
        self._last_state, self._last_state_steps = st, steps
        return st

    def _fast_context(self) -> tuple:
        """What a `_StreamState`'s sigmas need besides the sample's filter state
        (`kernel.state_sigmas`): (direction, ZUPT rate k (`_zupt_rate`), the constants (the
        navigation's start, the path bound's origin, `_bound_sigmas`), the path bound's
        accumulators and their rows, the number of states); kept until the gait estimate or
        the footfalls change (`_fast_gait`)."""
        gait, pb = self._fast_stash["gait"], self.path_bound
        consts = np.array([self._nav_start_t, pb._t0, *pb._p0, *self._bound_sigmas(), 1.0])
        ctx = self._fast_ctx = (
            gait.direction_ne, self._zupt_rate((*gait.snapshot(), self._gait_rate_hz)), consts,
            pb._buf, pb._n, self._fast.n)
        return ctx

    def _fast_gait(self, t: float) -> None:
        """`GaitEstimator.update` of the sample the stream just navigated (a stance change, or
        the end of the merge window), and what `_step` does after it."""
        fast = self._fast
        gait = self._fast_stash["gait"]
        fast.take_gait_counts(gait)
        north, east = fast.position
        gait.update(t, fast.decision, north, east)
        if gait.footfalls != self._footfalls_seen:
            self._footfalls_seen = gait.footfalls
            self.path_bound.add_footfall(*gait.last_footfall)
        if gait.version != self._gait_version_seen:
            self._note_gait()
        fast.set_gait(gait)
        self._fast_ctx = None

    def _fast_feed(self, code: int, t_s, gyro_rad_s, accel_m_s2) -> str | None:
        """`feed` of a sample the stream did not finish (``code``: `kernel.STREAM_*`)."""
        if code == kernel.STREAM_GAIT:
            self._fast_gait(float(t_s))
            return None
        reason = kernel.STREAM_REJECTIONS.get(code)
        if reason is not None:  # rejected by the gate's rules (counted)
            return reason
        if code == kernel.STREAM_PYTHON:  # nothing done: all in Python
            self._fast_leave()
            return self.feed(t_s, gyro_rad_s, accel_m_s2)
        if code == kernel.STREAM_GATE:  # the gate's rules in Python (nothing done yet)
            return self._fast_gate(t_s, gyro_rad_s, accel_m_s2)
        # the gate done: from the detector (CLIPPED) or from its decision (DECIDED) on in Python
        t = float(t_s)
        gyro, accel = _vector3(gyro_rad_s, "gyro_rad_s"), _vector3(accel_m_s2, "accel_m_s2")
        decision = self._fast.decision
        self._fast_leave()
        if code == kernel.STREAM_DECIDED:
            self._navigate_decided(t, gyro, accel, decision, None, None)
        else:
            self._navigate(t, gyro, accel, None, None, self.gate.last_clip_gyro)
        self._fast_enter()
        return None

    def _fast_gate(self, t_s, gyro_rad_s, accel_m_s2) -> str | None:
        """`feed` of a sample whose gate rules the stream leaves to Python (`InputGate.check`,
        given the stream's ceilings and last |gyro|); the stream navigates it if it can."""
        fast, gate = self._fast, self.gate
        fast.restore_gate(gate)
        reason, t, gyro, accel = self._checked(t_s, gyro_rad_s, accel_m_s2)
        if (reason is None and (gate.jump is not None or gate.rebased or gate.replayed
                                or gate.last_clip_gyro is not None)) or not fast.load_gate(
                gate, self._block_next()):
            self._fast_leave(gate_current=True)
            if reason is not None:
                return reason
            self._feed_checked(t, gyro, accel, None, None)
            self._fast_enter()
            return None
        if reason is not None:
            return reason
        code = self._fast_c.navigate(t, gyro, accel)
        if code == kernel.STREAM_DONE:
            return None
        if code == kernel.STREAM_GAIT:
            self._fast_gait(t)
            return None
        decision = fast.decision
        self._fast_leave()
        if code == kernel.STREAM_DECIDED:
            self._navigate_decided(t, gyro, accel, decision, None, None)
        else:  # PYTHON: a gap
            self._navigate(t, gyro, accel, None, None, None)
        self._fast_enter()
        return None

    # -- internals ----------------------------------------------------------------------------
    def _strapdown_velocities(self, t, gyros, accels, first, last):
        """`PeakRepair`'s touchdown fit: the strapdown's NED velocities at the rows
        first..last from the filter's state (`ekf.ZuptEkf.strapdown_velocities`, or the same
        numbers compiled: `kernel.strapdown_velocities`); None while not navigating (not
        aligned, degraded) or across a gap."""
        if not self._aligned or self.degraded or self._t_last is None:
            return None
        if kernel.STRAPDOWN_BACKEND == "c":
            return kernel.strapdown_velocities(self.ekf, self._t_last, self._max_gap_s, t,
                                               gyros, accels, first, last)
        dts = [t[0] - self._t_last] + [b - a for a, b in zip(t[:-1], t[1:], strict=True)]
        if not all(0.0 < dt <= self._max_gap_s for dt in dts):
            return None
        return self.ekf.strapdown_velocities(dts, gyros, accels, first, last)

    def _step(self, t, gyro, accel, stance, stance_velocity, rotation_noise) -> None:
        """One sample to navigate (accepted, and released by `PeakRepair`).
        ``rotation_noise``: None or the variances (rad^2) about the body axes of a rebuilt
        clipped peak, added after the propagation, then the clip's other terms
        (`clip_repair.PeakRepair`, `ekf.ZuptEkf.add_body_rotation_noise`)."""
        dt = None if self._t_last is None else t - self._t_last
        self._t_last = t
        self._steps += 1
        previous, self._stance = self._stance, stance
        if self._aligned and dt is not None and dt > self._max_gap_s:
            # A gap: the motion across it is unknown. Pause and re-align at the next rest,
            # keeping position and heading (their covariance is kept too).
            self.gaps += 1
            self._gap_from_t = t - dt
            self.degraded = True
            self._degraded_swing = False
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
        if self.degraded:  # confirmed again at the first stance after a swing
            if not stance:
                self._degraded_swing = True
            elif self._degraded_swing:
                self.degraded = False
        ekf = self.ekf
        ekf.propagate(dt, gyro, accel)
        if rotation_noise is not None:
            ekf.add_body_rotation_noise(rotation_noise[:3], rotation_noise[3:])
        zupt = stance
        if stance and self._tilt_cos_min > -1.0:
            # A footfall puts the foot back on the ground: its body vertical is within
            # zupt.max_tilt_change_deg of the last ZUPT's (while that is recent), else this is
            # a quiet instant of the swing and gets no ZUPT, unless this stance has by now
            # lasted longer than the one that set the reference (then that one was the swing's
            # and this vertical becomes the reference). The gait estimate still sees the
            # detector's decision, as the compiled kernel's rows do.
            w, x, y, z = ekf.q
            dx, dy, dz = 2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)
            rx, ry, rz, ref_t, ref_n, refused, own = self._tilt
            if not previous:  # a new stance
                refused = own = 0.0
            if (t - ref_t <= self._tilt_ref_max_s
                    and dx * rx + dy * ry + dz * rz < self._tilt_cos_min):
                refused += 1.0
                if refused <= ref_n:
                    zupt = False
                    self.tilt_rejections += 1
                    self._tilt = (rx, ry, rz, ref_t, ref_n, refused, own)
                else:
                    self._tilt = (dx, dy, dz, t, refused, refused, 1.0)
            else:
                self._tilt = (dx, dy, dz, t, ref_n + 1.0 if own else 1.0, refused, 1.0)
        if zupt:
            ekf.zero_velocity_update(stance_velocity)
            if self._zaru:
                ekf.zero_angular_rate_update(gyro)
        gait = self.gait
        gait.update(t, stance, ekf.pos[0], ekf.pos[1])
        if gait.footfalls != self._footfalls_seen:
            self._footfalls_seen = gait.footfalls
            self.path_bound.add_footfall(*gait.last_footfall)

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
        if not first and self._gap_from_t is not None:
            # The motion from the last navigated sample to this rest is unknown: a displacement
            # within the disc of radius v_max x unknown time, taken uniform in it (variance
            # R^2 / 4 per axis, all three axes).
            radius = cfg.input.gap_velocity_bound_mps * (t - self._gap_from_t)
            cov0[POS, POS] += np.eye(3) * (radius * radius / 4.0)
            self._gap_from_t = None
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
                            gyro_bias_rad_s=bias, same_track=not first)
        self._aligned = True
        self._tilt = (*self._tilt[:3], -math.inf, 0.0, 0.0, 0.0)  # the next stance sets it
        if first:
            self._nav_start_t = t
            self.path_bound.start(t, float(self._position_keep[0]),
                                  float(self._position_keep[1]))

    def _note_gait(self) -> None:
        """Record the sample rate (`sample_rate_hz`) with a new gait estimate."""
        self._gait_version_seen = self.gait.version
        self._gait_rate_hz = self._rate_hint or math.nan

    def _zupt_updates(self, rate_hz):
        """(ZUPT updates per second of stance, Hz; variance of each, m^2/s^2) at sample rate
        ``rate_hz``, as the EKF applies them (`ZuptEkf.zero_velocity_update`): with the
        correlation time tau, every m-th sample, m = max(1, round(tau f)), variance
        w^2 max(1, tau f / m); tau = 0: every sample, w^2 (the paper)."""
        w2 = self.cfg.zupt.sigma_mps ** 2
        ratio = self.cfg.zupt.correlation_s * rate_hz
        every = max(1, int(round(ratio)))
        return rate_hz / every, w2 * max(1.0, ratio / every)

    def _zupt_rate(self, gait_tuple) -> float:
        """The position variance rate k (m^2/s, on both axes) for a gait snapshot: eq. (11)'s
        ZUPT term with the ZUPTs the filter applies (`_zupt_updates`: decimated by the
        correlation time, so t_stance f counts the updates actually made), plus, for the
        15-state filter, the stance-common velocity s (`zupt.stance_velocity_sigma_mps`), which
        adds (s T)^2 per stride of period T (at most `ekf.MAX_STRIDE_S`), i.e. s^2 T per second.
        NaN while the gait is not known (or the equations cannot take it, see
        `analytic.analytic_bounds`)."""
        stride, stance, speed, _, _, rate = gait_tuple
        if not (math.isfinite(stride) and stride > stance > 0 and speed >= 0
                and math.isfinite(speed) and math.isfinite(rate) and rate > 0
                and stance * rate >= 1.0):
            return math.nan  # eqs. (11)/(12) need >= 1 ZUPT sample per stance
        rate, var = self._zupt_updates(rate)
        try:
            k = analytic.along_track_variance_rate_m2_per_s(stride, stance, rate, math.sqrt(var))
        except ValueError:
            return math.nan
        if self.cfg.filter.states == 15:
            k += self.cfg.zupt.stance_velocity_sigma_mps**2 * min(stride, MAX_STRIDE_S)
        return k

    def _zupt_rates(self, gait_tuples) -> np.ndarray:
        """`_zupt_rate` of each of V gait snapshots at once, (V,) m^2/s: the same operations
        elementwise (the same numbers), NaN where `_zupt_rate` gives NaN."""
        g = np.array(gait_tuples, dtype=float).reshape(-1, 6)
        stride, stance, speed, rate = g[:, 0], g[:, 1], g[:, 2], g[:, 5]
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            ok = (np.isfinite(stride) & (stride > stance) & (stance > 0) & (speed >= 0)
                  & np.isfinite(speed) & np.isfinite(rate) & (rate > 0)
                  & (stance * rate >= 1.0))
            w2 = self.cfg.zupt.sigma_mps ** 2  # `_zupt_updates`, elementwise
            ratio = self.cfg.zupt.correlation_s * rate
            every = np.maximum(1.0, np.rint(ratio))
            f = rate / every
            frac = ratio / every
            w = np.sqrt(w2 * np.where(frac > 1.0, frac, 1.0))
            # `analytic.along_track_variance_rate_m2_per_s`: its checks, then eq. (11)
            ok &= np.isfinite(f) & (f > 0) & np.isfinite(w) & (w > 0) & (stance * f >= 1.0)
            k = (2.0 - stride / 4.0) * stride * w * w / (stance * f)
            if self.cfg.filter.states == 15:
                k = k + self.cfg.zupt.stance_velocity_sigma_mps**2 * np.minimum(stride,
                                                                                 MAX_STRIDE_S)
        return np.where(ok, k, np.nan)

    def _bound_sigmas(self) -> tuple:
        """The analytic bound's ARW (rad/sqrt(s)), initial heading sigma (rad) and vertical
        gyro bias sigma (rad/s; 0 but for the 15-state filter without ZARU), as
        `_path_sigmas` takes them."""
        c = self.cfg
        bias = (c.imu.gyro_bias_sigma_rad_s if c.filter.states == 15 and not c.zupt.zaru
                else 0.0)
        return (c.imu.arw_rad_per_sqrt_s, math.radians(c.alignment.initial_heading_sigma_deg),
                bias)

    def _path_sigmas(self, t, north, east, dir_n, dir_e, moments, k):
        """Path-aware analytic (sigma_par, sigma_perp), m (`path_bound.path_sigmas_m`): ARW,
        the initial heading sigma and, for the 15-state filter without ZARU (where the vertical
        gyro bias is unobservable), its initial sigma."""
        c = self.cfg
        bias = (c.imu.gyro_bias_sigma_rad_s if c.filter.states == 15 and not c.zupt.zaru
                else 0.0)
        return path_sigmas_m(t, north, east, dir_n, dir_e, moments[0], k,
                             c.imu.arw_rad_per_sqrt_s,
                             math.radians(c.alignment.initial_heading_sigma_deg), moments[1],
                             bias)

    def analytic_validity(self):
        """The validity checks of the analytic bound for the current gait estimate: a dict of
        ``vrw_ratio``, ``vrw_flag``, ``high_arw_ratio``, ``high_arw_flag`` (`analytic`), or None
        while the gait is not known. A raised flag means the model does not apply. The VRW
        ratio is taken against the rate k the bound uses (`_zupt_rate`), the high-ARW ratio
        against the variance of one ZUPT update (`_zupt_updates`)."""
        gait = self._gait_tuple()
        stride, stance, speed, _, _, rate = gait
        k = self._zupt_rate(gait)
        if math.isnan(k):
            return None
        c = self.cfg
        g = self.gravity_m_s2 if self.gravity_m_s2 > 0 else STANDARD_GRAVITY_M_S2
        swing = stride - stance
        r_vrw = analytic.vrw_negligibility_ratio(c.imu.vrw_m_s_per_sqrt_s, swing,
                                                 c.zupt.sigma_mps, stance, rate,
                                                 zupt_rate_m2_per_s=k)
        r_arw = analytic.high_arw_ratio(c.imu.arw_rad_per_sqrt_s, swing,
                                        math.sqrt(self._zupt_updates(rate)[1]), g)
        return {"vrw_ratio": r_vrw, "vrw_flag": r_vrw > analytic.VRW_FLAG_RATIO,
                "high_arw_ratio": r_arw, "high_arw_flag": r_arw > analytic.HIGH_ARW_FLAG_RATIO}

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
        k = self._zupt_rate(self._gait_tuple())
        if math.isnan(k):
            return (float(par), float(perp), math.nan, math.nan)
        prov = self._provisional
        pos = prov[3][4] if prov is not None and prov[1] else self.ekf.pos
        moment, (tr, n, e) = self.path_bound.moment(max(t, self._nav_start_t), pos[0], pos[1])
        a_par, a_perp = self._path_sigmas(tr, n, e, *g.direction_ne, moment, k)
        return (float(par), float(perp), float(a_par), float(a_perp))

    def _sigmas_batch(self, t, aligned, pcov, nav_start_t, gait_version, snapshots, pos,
                      footfalls):
        """`_sigmas` for every row of a `run` call (``pos`` (N, 3) and ``footfalls`` (N,): the
        position and the footfall count of each row; ``gait_version`` (N,) the gait estimate
        of each row), each row looking its estimate up in the sorted table of the V estimates
        (O(N log V)); the rows themselves in `_sigmas_rows`, or in one pass of the compiled
        kernel (`kernel.row_sigmas`, the same numbers). Returns ((par, perp, a_par, a_perp),
        direction (N, 2))."""
        versions = np.array(sorted(snapshots))
        snaps = [snapshots[v] for v in versions.tolist()]
        dirs = np.array([(s[3], s[4]) for s in snaps], dtype=float).reshape(-1, 2)
        rates = self._zupt_rates(snaps)
        table = self.path_bound.table() if self.path_bound.started else None
        row = np.searchsorted(versions, gait_version)
        if kernel.SIGMAS_BACKEND == "c":
            return kernel.row_sigmas(t, aligned, pcov, pos, row, dirs, rates, footfalls, table,
                                     nav_start_t, self.path_bound, *self._bound_sigmas())
        return self._sigmas_rows(t, aligned, pcov, nav_start_t, row, dirs, rates, table, pos,
                                 footfalls)

    def _sigmas_rows(self, t, aligned, pcov, nav_start_t, row, dirs, rates, table, pos,
                     footfalls):
        """The rows of `_sigmas_batch` (``row`` (N,): the index of each row's estimate in
        ``dirs`` (V, 2) and ``rates`` (V,), `_zupt_rate`; ``table``: `PathBound.table` or
        None), vectorised in chunks of rows (temporaries bounded by the chunk)."""
        n = t.shape[0]
        par, perp = np.empty(n), np.empty(n)
        a_par, a_perp = np.full(n, np.nan), np.full(n, np.nan)
        direction = np.empty((n, 2))
        for c0 in range(0, n, _SIGMA_CHUNK_ROWS):
            rows = slice(c0, min(n, c0 + _SIGMA_CHUNK_ROWS))
            dir_n, dir_e = dirs[row[rows], 0], dirs[row[rows], 1]
            pc = pcov[rows]
            par[rows], perp[rows] = analytic_bridge.directional_sigmas(
                pc[:, 0, 0], pc[:, 0, 1], pc[:, 1, 1], dir_n, dir_e)
            direction[rows, 0], direction[rows, 1] = dir_n, dir_e
            k = rates[row[rows]]
            sel = aligned[rows] & ~np.isnan(k)
            if table is None or not sel.any():
                continue
            idx = c0 + np.flatnonzero(sel)
            tt = np.maximum(t[idx], nav_start_t)
            moment, (tr, north, east) = self.path_bound.moment_batch(
                tt, pos[idx, 0], pos[idx, 1], footfalls[idx], table)
            a_par[idx], a_perp[idx] = self._path_sigmas(tr, north, east, dir_n[sel], dir_e[sel],
                                                        moment, k[sel])
        par[~aligned] = np.nan
        perp[~aligned] = np.nan
        return (par, perp, a_par, a_perp), direction

    def _state(self, t) -> NavState:
        ekf = self.ekf
        self._follow_waiting()
        prov = self._provisional
        if prov is not None and prov[1]:  # waiting for the touchdown fit (module docstring)
            t = prov[2]
        sig = self._sigmas(t)
        if prov is not None and prov[1]:
            q, _, _, v, p = prov[3]
            position, velocity = np.array(p), np.array(v)
        else:
            q = ekf.q
            position = (ekf.p if self._aligned else self._position_keep).copy()
            velocity = ekf.v.copy() if self._aligned else np.zeros(3)
        st = NavState(
            t_s=t, accepted=True, rejection=None, aligned=self._aligned, stance=self._stance,
            position_m=position, velocity_mps=velocity,
            attitude_q=q, covariance=ekf.cov.copy(), sigma_par_m=sig[0],
            sigma_perp_m=sig[1], sigma_par_analytic_m=sig[2], sigma_perp_analytic_m=sig[3],
            walking_direction_ne=self.gait.direction_ne, gyro_bias_rad_s=ekf.bg)
        self._last_state = st
        self._last_state_steps = self._state_key()  # what it describes
        return st

    def _state_key(self) -> tuple:
        """What `_state` describes: the navigated samples, and the waiting rows the
        provisional strapdown has followed."""
        prov = self._provisional
        return self._steps, (0 if prov is None else prov[1])

    def _follow_waiting(self) -> None:
        """Advance the provisional strapdown (``_provisional``) over the rows newly waiting
        for the touchdown fit (module docstring); drop it once none wait. It starts only from
        an aligned, undegraded filter and stops following at a gap."""
        waiting = self.repair.waiting
        prov = self._provisional
        if not waiting:
            self._provisional = None
            return
        if prov is None or prov[0] is not waiting:
            if not self._aligned or self.degraded or self._t_last is None:
                self._provisional = None
                return
            prov = self._provisional = [waiting, 0, self._t_last, self.ekf.strapdown_start(),
                                        True]
        if not prov[4]:
            return
        _, n, t_prev, state, _ = prov
        step, max_gap = self.ekf.strapdown_step, self._max_gap_s
        for row in waiting[n:]:
            dt = row[0] - t_prev
            if not 0.0 < dt <= max_gap:
                prov[4] = False
                break
            state = step(state, dt, row[1], row[2])
            t_prev = row[0]
            n += 1
        prov[1], prov[2], prov[3] = n, t_prev, state

    def _rejected_state(self, t, reason) -> NavState:
        last = self.state()  # the last accepted sample's (built here if `feed` was used)
        if last is None:
            last = self._state(t)
        values = {f.name: getattr(last, f.name) for f in fields(NavState)}
        values["accepted"], values["rejection"] = False, reason
        return NavState(**values)


class _RunOutputs:
    """The per-row outputs of one `Navigator._run_admitted` call in their final arrays: the
    kernel writes its rows in place (`kernel_outputs`); the Python loop's rows are buffered
    (`add`) and copied in every `_COV_FLUSH_ROWS` rows (`flush`)."""

    def __init__(self, n: int, n_states: int, keep_full_covariance: bool):
        self.pos, self.vel, self.bias = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
        self.q = np.empty((n, 4))
        self.acov, self.vcov, self.pcov = (np.empty((n, 3, 3)) for _ in range(3))
        self.cov = np.empty((n, n_states, n_states)) if keep_full_covariance else None
        self.aligned = np.zeros(n, dtype=bool)
        self.gait = np.zeros(n, dtype=np.int32)  # gait version of each row
        self.foot = np.zeros(n, dtype=np.int32)  # footfalls seen at each row
        self._rows = []  # buffered Python-loop rows: (row, pos, vel, q, bias, version, feet)
        self._covs = []  # their covariance arrays (a fresh array after every step)
        self._aligned = []

    def kernel_outputs(self) -> tuple:
        return (self.pos, self.vel, self.q, self.bias, self.acov, self.vcov, self.pcov,
                self.cov)

    def add(self, row, pos, vel, q, bias, cov, aligned, version, feet) -> None:
        self._rows.append((row, *pos, *vel, *q, *bias, version, feet))
        self._covs.append(cov)
        self._aligned.append(aligned)
        if len(self._covs) == _COV_FLUSH_ROWS:
            self.flush()

    def flush(self) -> None:
        if not self._rows:
            return
        vals = np.array(self._rows, dtype=float)
        rows = vals[:, 0].astype(np.int64)
        self.pos[rows], self.vel[rows] = vals[:, 1:4], vals[:, 4:7]
        self.q[rows], self.bias[rows] = vals[:, 7:11], vals[:, 11:14]
        self.gait[rows], self.foot[rows] = vals[:, 14], vals[:, 15]
        self.aligned[rows] = self._aligned
        block = np.array(self._covs)
        self.acov[rows], self.vcov[rows] = block[:, ATT, ATT], block[:, VEL, VEL]
        self.pcov[rows] = block[:, POS, POS]
        if self.cov is not None:
            self.cov[rows] = block
        self._rows.clear()
        self._covs.clear()
        self._aligned.clear()


def _vector3(v, name: str) -> tuple:
    """A 3-vector (any sequence or array of 3 numbers) as a tuple of Python floats."""
    if v.__class__ is tuple and len(v) == 3:  # the ROS node's (decoded messages): as it is
        a, b, c = v
        if a.__class__ is float and b.__class__ is float and c.__class__ is float:
            return v
    if isinstance(v, np.ndarray):
        if v.size != 3:
            raise ValueError(f"{name} must have 3 components, got shape {v.shape}")
        return tuple(v.astype(float).reshape(3).tolist())
    out = tuple(float(c) for c in v)
    if len(out) != 3:
        raise ValueError(f"{name} must have 3 components, got {len(out)}")
    return out


def _concatenate(parts) -> NavResult:
    """One `NavResult` of consecutive ones (counters: the last's)."""
    last = parts[-1]
    out = {}
    for name, value in last.__dict__.items():
        if isinstance(value, np.ndarray):
            out[name] = np.concatenate([p.__dict__[name] for p in parts])
        else:
            out[name] = value
    res = NavResult(**{k: v for k, v in out.items() if k != "covariance"})
    if "covariance" in out:
        res.covariance = out["covariance"]
    return res
