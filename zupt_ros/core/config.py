"""Configuration: datasheet units in, SI out, one schema for YAML, Python and ROS parameters.

`NavConfig` mirrors ``config/zupt.yaml`` (``zupt_node: ros__parameters:``). Every key is declared
once here with its default, unit, description and allowed range; the ROS node declares its
parameters from the same schema (`parameter_schema`). Values are stored in the datasheet units
their names carry (``imu.gyro_arw_deg_rt_h``); the ``*_si`` / ``to_*`` accessors convert to SI,
the only place the numerical core reads them.
"""

from __future__ import annotations

import dataclasses
import fnmatch
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from zupt_ros.core import kalman, units
from zupt_ros.core.detectors import DEFAULT_THRESHOLDS, DETECTOR_TYPES, DetectorParams


class ConfigError(ValueError):
    """A configuration value is missing, unknown, of the wrong type or out of range."""


NODE_NAME = "zupt_node"
#: A parameter file larger than this is refused unread (a config file is a few kB).
MAX_PARAMETER_FILE_BYTES = 1 << 20
#: Deepest mapping / list nesting accepted in a parameter file.
MAX_PARAMETER_FILE_DEPTH = 16
#: Parameters every rclpy node has; accepted in a parameter file, not part of NavConfig.
ROS_NODE_PARAMETERS = frozenset({"use_sim_time", "start_type_description_service"})
ROS_NODE_PARAMETER_PREFIXES = ("qos_overrides.",)
_INT64_MIN, _INT64_MAX = -(2**63), 2**63 - 1


def _p(default, description, unit="", lo=None, hi=None, read_only=False, choices=None):
    return field(default=default, metadata=dict(description=description, unit=unit, min=lo,
                                                max=hi, read_only=read_only, choices=choices))


@dataclass
class ImuConfig:
    """IMU error model in datasheet units.

    The defaults are deliberately conservative for a consumer MEMS IMU on a shoe: the effective
    noise of a foot-mounted IMU includes foot micro-motion, vibration and scale errors that no
    datasheet lists. They are one setting for all the real recordings of the accuracy bench
    (never per file; README, accuracy section); set your own IMU's datasheet values for the
    analytic bounds of eqs. (11)/(12).
    """

    gyro_arw_deg_rt_h: float = _p(2.0, "gyro angle random walk", "deg/sqrt(h)", 0.0, 1000.0)
    accel_vrw_mg_rt_hz: float = _p(1.0, "accelerometer velocity random walk", "mg/sqrt(Hz)",
                                   0.0, 100.0)
    gyro_bias_rw_deg_h_rt_h: float = _p(
        10.0, "gyro bias random walk (15-state filter only)", "deg/h/sqrt(h)", 0.0, 1.0e5)
    accel_bias_rw_ug_rt_h: float = _p(
        1000.0, "accelerometer bias random walk (15-state filter only)", "micro-g/sqrt(h)",
        0.0, 1.0e7)
    gyro_bias_sigma_deg_h: float = _p(
        100.0, "initial gyro bias uncertainty (15-state filter only)", "deg/h", 0.0, 1.0e6)
    accel_bias_sigma_ug: float = _p(
        5000.0, "initial accelerometer bias uncertainty (15-state filter only)", "micro-g",
        0.0, 1.0e6)
    gyro_range_rad_s: float = _p(34.9, "gyro full scale per axis (2000 deg/s): a sample at or "
                                 "beyond it is used, flagged clipped on that axis", "rad/s",
                                 0.1, 1000.0)
    accel_range_m_s2: float = _p(156.9, "accelerometer full scale per axis (16 g): a sample at "
                                 "or beyond it is used, flagged clipped", "m/s^2", 1.0, 10000.0)
    # Saturation found without the range (`input_gate`): a gyro axis that flat-tops at one
    # level twice has found its ceiling. 200 deg/s: a foot walking slowly or at rest never
    # saturates a gyro, so flat stretches below it are motion. 0.5 %: the Koroglu 3DM-GX5
    # ceiling wanders by 0.4 % through the factory compensation. 20 ms: 4 samples at 200 Hz;
    # with the repeated level it leaves the walks' smooth peaks and plateaus unflagged.
    gyro_clip_min_deg_s: float = _p(200.0, "auto-detected gyro saturation: only flat tops "
                                    "above this rate count", "deg/s", 1.0, 1.0e5)
    gyro_clip_tolerance: float = _p(0.005, "auto-detected gyro saturation: largest spread of a "
                                    "flat top, as a fraction of the rate", "", 0.0, 0.1)
    gyro_clip_flat_ms: float = _p(20.0, "auto-detected gyro saturation: shortest flat top; one "
                                  "makes its level the axis's ceiling, and samples at it are "
                                  "clipped", "ms", 1.0, 1000.0)
    # The band below a learnt ceiling within which a sample of that axis and sign is clipped.
    # A compensated output does not clip at one level: the raw channel clips, then scale and
    # cross-axis terms move the output (the Koroglu 3DM-GX5's y flat tops drift over 498-512
    # deg/s around their learnt 498-507), and a partly clipped sample enters and leaves each
    # top below its level: at 0.5 % (the tolerance) 7-282 such y samples per run are left
    # unflagged (0.7-1.5 % below, at most 3.1 %; `bench/clip_flag_diagnostics.py`). 3 % (the
    # compensated-level spread reasoned for ``gyro_clip_shared_band``) flags them and lowers
    # the runs' touch-down innovations and RMSE (mean 4.00 -> 2.74 m, worst 8.81 -> 5.35 m),
    # but the larger rebuilt peaks turn the fast walk Koroglu 35 (0.41 -> 1.41 m) and run 53
    # (3.4 -> 5.1 m): not the default (README, accuracy).
    gyro_clip_band: float = _p(0.005, "auto-detected gyro saturation: band below a learnt "
                               "ceiling within which a sample of that axis and sign is clipped, "
                               "as a fraction of the ceiling", "", 0.0, 0.2)
    # One full scale for the three axes (a MEMS gyro has one range setting per device): once an
    # axis has shown its ceiling, a sample on an axis and sign without a ceiling of its own
    # within this band below the lowest learnt level is clipped, on a flat step (within
    # ``gyro_clip_tolerance`` of the sample before: a smooth peak passing the level is not).
    # The reasoned band is 3 %: a factory-compensated output of a clipped channel is the raw
    # clip level plus cross-axis terms of the other axes' rates (Koroglu 3DM-GX5 runs: 2 % of
    # x, 0.5-1 % of z on y's flat tops), and the learnt levels of the axes and signs spread over
    # 492-507 deg/s. Off by default: measured, 3 % makes the runs worse on average (4.00 ->
    # 4.28 m mean; worst 8.81 -> 8.43 m) and Koroglu 35 0.41 -> 0.48 m, through the rotation
    # noise of the rebuilt x / z clips, not their rebuilt rates (README, accuracy;
    # `bench/clip_flag_effect.py`).
    gyro_clip_shared_band: float = _p(0.0, "auto-detected gyro saturation: band below the "
                                      "lowest learnt ceiling within which a sample on any axis "
                                      "is clipped (one full scale per device; 0 = off)", "",
                                      0.0, 0.2)
    # Hard limits: no MEMS gyro or accelerometer on a foot outputs values this far beyond its
    # full scale (the analog path saturates at the range); such a value is a bus, decoding or
    # driver error. Twice the largest common gyro range (2 x 2000 deg/s) and 50 g (3 x a 16 g
    # range, above any heel-strike peak a 16 g part can report).
    gyro_hard_limit_rad_s: float = _p(69.8, "gyro magnitude per axis beyond which a sample is "
                                      "physically impossible and rejected (beyond_hard_limit)",
                                      "rad/s", 0.1, 10000.0)
    accel_hard_limit_m_s2: float = _p(490.3, "accelerometer magnitude per axis beyond which a "
                                      "sample is physically impossible and rejected", "m/s^2",
                                      1.0, 100000.0)

    @property
    def arw_rad_per_sqrt_s(self) -> float:
        return units.arw_deg_per_sqrt_h_to_rad_per_sqrt_s(self.gyro_arw_deg_rt_h)

    @property
    def vrw_m_s_per_sqrt_s(self) -> float:
        return units.vrw_mg_per_sqrt_hz_to_m_s_per_sqrt_s(self.accel_vrw_mg_rt_hz)

    @property
    def gyro_bias_rw_rad_s_per_sqrt_s(self) -> float:
        return units.gyro_bias_deg_per_h_to_rad_per_s(self.gyro_bias_rw_deg_h_rt_h) / 60.0

    @property
    def accel_bias_rw_m_s2_per_sqrt_s(self) -> float:
        return units.accel_bias_micro_g_to_m_s2(self.accel_bias_rw_ug_rt_h) / 60.0

    @property
    def gyro_clip_min_rad_s(self) -> float:
        return self.gyro_clip_min_deg_s * units.DEG_TO_RAD

    @property
    def gyro_clip_flat_s(self) -> float:
        return self.gyro_clip_flat_ms * 1e-3

    @property
    def gyro_bias_sigma_rad_s(self) -> float:
        return units.gyro_bias_deg_per_h_to_rad_per_s(self.gyro_bias_sigma_deg_h)

    @property
    def accel_bias_sigma_m_s2(self) -> float:
        return units.accel_bias_micro_g_to_m_s2(self.accel_bias_sigma_ug)


# Stride periods of human gait (walking 0.9-1.4 s, running 0.6-0.9 s): the footfall detector's
# period estimate starts at 1.2 s and is kept within 0.4-2.0 s.
FOOTFALL_DEFAULT_PERIOD_S = 1.2
FOOTFALL_MIN_PERIOD_S = 0.4
FOOTFALL_MAX_PERIOD_S = 2.0
FOOTFALL_STAND_S = 1.0  # a stance this long is a stand, not a footfall of a gait


@dataclass
class DetectorConfig:
    type: str = _p("footfall", "stance detector: footfall (threshold following each footfall's "
                   "quietest level, any gait), shoe, are, mv, mag, adaptive", "",
                   choices=DETECTOR_TYPES)
    window_s: float = _p(0.02, "trailing detector window", "s", 0.001, 1.0)
    threshold: float = _p(0.0, "threshold on the detector statistic; 0 = the type's default "
                          "(shoe 3e4, are 3e4, mv 1e2, mag 3e3; adaptive: its fallback; "
                          "footfall: its absolute floor, 3e4)", "", 0.0, 1e12)
    accel_sigma_m_s2: float = _p(0.01, "detector accelerometer noise scale", "m/s^2", 1e-6, 10.0)
    gyro_sigma_deg_s: float = _p(0.1, "detector gyro noise scale", "deg/s", 1e-6, 100.0)
    min_stance_s: float = _p(0.0, "minimum stance before ZUPTs start", "s", 0.0, 1.0)
    min_swing_s: float = _p(0.1, "minimum swing before a new stance may start", "s", 0.0, 2.0)
    max_flicker_s: float = _p(0.02, "a swing this short inside a stance is a flicker: stance may "
                              "resume at once", "s", 0.0, 0.5)
    adaptive_horizon_s: float = _p(3.0, "adaptive threshold: statistic history", "s", 0.5, 60.0)
    adaptive_update_s: float = _p(0.1, "adaptive threshold: update period", "s", 0.001, 10.0)
    adaptive_fraction: float = _p(0.3, "adaptive threshold position between the low and high "
                                  "quantiles of log statistic", "", 0.0, 1.0)
    footfall_floor_ratio: float = _p(4.0, "footfall: stance within this factor of the lowest "
                                     "statistic of the last 1.5 strides (K)", "", 1.0, 1000.0)
    footfall_swing_ratio: float = _p(0.1, "footfall: the threshold stays below this fraction of "
                                     "the swing's peak angular-rate term (rho)", "", 1e-6, 1.0)
    footfall_learning_contrast: float = _p(0.0, "footfall: while no footfall floor is known "
                                           "(stream start, after a stand) stance is below this "
                                           "fraction of the swing's peak angular-rate term (c)",
                                           "", 0.0, 0.1)

    def to_params(self, rate_hz: float, gravity_m_s2: float) -> DetectorParams:
        """Detector settings in samples and SI at a sample rate."""
        def samples(seconds):
            return max(1, int(round(seconds * rate_hz)))
        return DetectorParams(
            type=self.type, window_samples=max(2, samples(self.window_s)),
            threshold=self.threshold or DEFAULT_THRESHOLDS[self.type],
            accel_sigma_m_s2=self.accel_sigma_m_s2,
            gyro_sigma_rad_s=self.gyro_sigma_deg_s * units.DEG_TO_RAD,
            gravity_m_s2=gravity_m_s2, min_stance_samples=samples(self.min_stance_s),
            min_swing_samples=samples(self.min_swing_s),
            max_flicker_samples=int(round(self.max_flicker_s * rate_hz)),
            adaptive_horizon_samples=max(10, samples(self.adaptive_horizon_s)),
            adaptive_every_samples=samples(self.adaptive_update_s),
            adaptive_fraction=self.adaptive_fraction,
            footfall_floor_ratio=self.footfall_floor_ratio,
            footfall_swing_ratio=self.footfall_swing_ratio,
            footfall_default_period_samples=samples(FOOTFALL_DEFAULT_PERIOD_S),
            footfall_min_period_samples=samples(FOOTFALL_MIN_PERIOD_S),
            footfall_max_period_samples=samples(FOOTFALL_MAX_PERIOD_S),
            footfall_learning_contrast=self.footfall_learning_contrast,
            footfall_stand_samples=samples(FOOTFALL_STAND_S))


@dataclass
class ZuptConfig:
    sigma_mps: float = _p(0.05, "ZUPT velocity measurement noise w (paper: 0.001-0.1)", "m/s",
                          1e-5, 10.0)
    correlation_s: float = _p(
        0.02, "correlation time of the foot's residual stance velocity: one ZUPT per this "
        "interval of a stance (decimated, variance sigma_mps^2), so a stance's information does "
        "not grow with the sample rate; 0 = a ZUPT at every sample (the paper)", "s", 0.0, 1.0)
    stance_velocity_sigma_mps: float = _p(
        0.03, "sigma per axis of the foot's residual velocity common to a whole stance (slow "
        "roll, slip): no ZUPT of that stance can remove it, so each stride of length T "
        "(stance start to stance start, at most 2 s) adds (this * T)^2 to the position "
        "variance (15-state filter only; 9 states are the paper's model); 0 = off", "m/s",
        0.0, 10.0)
    roll_lever_sigma_m: float = _p(
        0.1, "sigma of the IMU's height above the point the foot rolls about in stance (heel, "
        "then the ball of the foot; an instep- or heel-mounted IMU sits 0.05-0.1 m above the "
        "sole): a rolling foot moves the IMU at omega x h up_b while every ZUPT pins it, so "
        "each stride is off by about h w T (w = the stance's mean omega x up_b, T the stride), "
        "the same h for the whole walk: a consider term h^2 u u^T, u = sum_k w_k T_k, of the "
        "horizontal position covariance (15-state filter only; 0 = off)", "m", 0.0, 1.0)
    # chi-square with 3 dof: P(NIS > 16.27) = 1e-3 for a consistent filter
    innovation_gate: float = _p(
        16.27, "ZUPT NIS beyond which an innovation is impossible under the model (chi-square, "
        "3 dof; 16.27 = p 0.001): the update is still made in full; the unexplained velocity "
        "adds position variance over the swing and a heading kick carried in the position "
        "covariance only (15-state filter only; 0 = off)", "", 0.0, 1.0e9)
    # A foot at rest stands on the ground, whose slope changes little between footfalls; a
    # shoe on a surface tilted by more than 45 deg would slip (friction coefficient <= 1). The
    # walks of the accuracy bench change tilt by at most 21 deg (median 2 deg) from one stance
    # to the next; the quiet instant in a running swing, which the detector can take for a
    # footfall, is 45-160 deg from the stance before it (foot plantar-flexed).
    max_tilt_change_deg: float = _p(
        45.0, "a stance sample whose body vertical (filter attitude) is more than this from "
        "the one at the last ZUPT gets no ZUPT (a quiet instant in the swing, not a footfall), "
        "unless its stance has lasted longer than the one that set that reference; 0 = off",
        "deg", 0.0, 180.0)
    # 1 s: a running stride (stance to stance) lasts 0.6-0.9 s; a reference older than about
    # one stride no longer says how the foot stands (missed footfalls, a tilt error grown in
    # free inertial navigation), so the next stance is taken as it comes. A backstop: a stance
    # lasting longer than the reference's already replaces a wrong reference.
    tilt_reference_max_s: float = _p(
        1.0, "the last ZUPT's body vertical is the reference of max_tilt_change_deg for this "
        "long; after it the next stance is taken whatever its tilt", "s", 0.0, 100.0)
    zaru: bool = _p(False, "also apply a zero-angular-rate update during stance "
                    "(needs filter.states = 15)", "")
    zaru_sigma_deg_s: float = _p(1.0, "ZARU angular rate noise (foot micro-motion included)",
                                 "deg/s", 1e-6, 100.0)


@dataclass
class FilterConfig:
    states: int = _p(15, "error states: 9 (attitude, velocity, position, as in the paper) or 15 "
                     "(+ gyro and accelerometer biases)", "", 9, 15, read_only=True,
                     choices=(9, 15))
    formulation: str = _p("invariant", "error formulation of the 15-state filter: invariant "
                          "(right-invariant EKF on SE_2(3), heading stays unobservable) or "
                          "standard; the 9-state filter is always the paper's standard EKF", "",
                          choices=kalman.FORMULATIONS)
    gravity_m_s2: float = _p(0.0, "gravity magnitude; 0 = estimate from the initial rest",
                             "m/s^2", 0.0, 20.0)
    clip_excess_rate_deg_s: float = _p(
        500.0, "how far above a clipped gyro reading the true rate may be: caps a reconstructed "
        "peak, and bounds the rotation noise of a clip too long to reconstruct", "deg/s", 0.0,
        1.0e5)
    # Clipped peaks (`clip_repair`): 200 ms holds the longest flat top of the Koroglu runs
    # (33 samples at 200 Hz). The rebuilt rate's error: 4252 real swing peaks of walks whose
    # gyro does not saturate there (Koroglu 31-36, same sensor and rate as the runs; gaitmap;
    # x-io) clipped at 200-400 deg/s (`bench/clip_repair_calibration.py`; no evaluation run
    # used): the excess rotation's error grows with the clip's duration T, not with the
    # rebuilt excess; RMS-matched S T with S = 40 deg/s over all clips, 44 deg/s over those
    # longer than 25 ms (the runs' typical clips): 45 deg/s.
    clip_repair_max_ms: float = _p(
        200.0, "longest gyro clip whose peak is reconstructed: its samples are held until it "
        "ends (their outputs come that much later); 0 = navigate clipped samples as read",
        "ms", 0.0, 2000.0)
    # The touchdown fit (`clip_repair`): a running swing lasts 0.4-0.6 s and a walking one
    # under 0.7 s; 0.8 s covers the rest of any swing after its clip, and a hold that finds no
    # footfall by then (a missed stance) is released unfitted rather than fitted to the
    # stance after.
    clip_touchdown_max_ms: float = _p(
        800.0, "a swing's rebuilt gyro clips are held until its footfall, at most this long, "
        "and their excess rotation fitted so the foot is still at the footfall (the stance's "
        "first detector.window_s); their outputs come that much later; 0 = off", "ms", 0.0,
        2000.0)
    # The touchdown fit's velocity error (`clip_repair._fitted_covariance`), calibrated on
    # simulated clipped jog / run swings, where the true excess is known (232 clipped runs,
    # 6 seeds, the test_clip_repair set, range learnt as by default, so the fit also absorbs
    # the state error of the first, unflagged clips): the RMS of (fitted - true) / sigma is 1.06 at
    # 0.15 m/s (1.49 at 0.10, 0.83 at 0.20; every one within 3 sigma at all three). For scale,
    # a real running swing without any clip reaches its footfall off by 0.07-0.18 m/s (|y|,
    # median per recording, Koroglu runs; bench/touchdown_innovation.py).
    clip_fit_velocity_sigma_mps: float = _p(
        0.15, "sigma per axis of a touchdown's velocity error from all but the gyro clips: sizes "
        "the uncertainty of each fitted clip excess (heading kick and position error booked "
        "from it, consider terms)", "m/s", 0.0, 10.0)
    clip_fit_rate_sigma_deg_s: float = _p(
        45.0, "error (1 sigma) of a reconstructed peak's rate, averaged over the clip: a clip of "
        "duration T adds rotation noise (this x T)^2 about the clipped axis, once", "deg/s",
        0.0, 1.0e4)

    gyro_scale_sigma: float = _p(
        0.01, "gyro scale-factor and misalignment error: each step's heading change dpsi adds "
        "heading noise of sigma this * |dpsi| at the next stance, and, as one error for the "
        "whole walk, the net turn's rotation of the track (position covariance only)", "", 0.0,
        1.0)

    @property
    def formulation_used(self) -> str:
        """The formulation the filter runs: 9 states are always the paper's standard EKF."""
        return self.formulation if self.states == 15 else "standard"

    @property
    def clip_excess_rate_rad_s(self) -> float:
        return self.clip_excess_rate_deg_s * units.DEG_TO_RAD

    @property
    def clip_repair_max_s(self) -> float:
        return self.clip_repair_max_ms * 1e-3

    @property
    def clip_touchdown_max_s(self) -> float:
        return self.clip_touchdown_max_ms * 1e-3

    @property
    def clip_fit_rate_sigma_rad_s(self) -> float:
        return self.clip_fit_rate_sigma_deg_s * units.DEG_TO_RAD


@dataclass
class AlignmentConfig:
    initial_yaw_deg: float = _p(90.0, "initial heading of the sensor x axis: ENU yaw "
                                "(REP-103), counter-clockwise from odom +x (east); 90 = "
                                "north, +y of odom", "deg", -360.0, 360.0)
    initial_heading_sigma_deg: float = _p(0.0, "initial heading uncertainty (paper: 0)", "deg",
                                          0.0, 180.0)
    rest_s: float = _p(1.0, "initial rest used for alignment (at most)", "s", 0.05, 60.0)
    min_rest_s: float = _p(0.03, "shortest rest accepted for alignment (a recording that "
                           "starts in motion aligns at its first stance this long)", "s",
                           0.005, 60.0)
    gravity_min_m_s2: float = _p(9.0, "a rest whose |mean specific force| is below this is "
                                 "refused for alignment (counted)", "m/s^2", 0.0, 20.0)
    gravity_max_m_s2: float = _p(10.6, "a rest whose |mean specific force| is above this is "
                                 "refused for alignment (counted)", "m/s^2", 0.0, 20.0)
    tilt_sigma_floor_deg: float = _p(0.0, "lower bound of the initial roll/pitch sigma", "deg",
                                     0.0, 10.0)
    estimate_gyro_bias: bool = _p(False, "take the mean gyro at the initial rest as its bias", "")

    @property
    def initial_yaw_ned_rad(self) -> float:
        """The NED yaw the core uses (clockwise from north): pi/2 - the ENU yaw (the one
        conversion of this key)."""
        return math.radians(90.0 - self.initial_yaw_deg)


@dataclass
class InputConfig:
    max_gap_s: float = _p(0.1, "longest accepted gap between samples; longer gaps pause "
                          "navigation until the next rest (re-alignment, position kept)", "s",
                          0.001, 60.0)
    nominal_rate_hz: float = _p(0.0, "expected IMU rate (0 = not checked)", "Hz", 0.0, 10000.0)
    reset_on_time_jump: bool = _p(True, "re-initialise when the stamps jump back and stay back "
                                  "(10 samples; else keep rejecting them); a jump forward is "
                                  "a gap", "")
    gap_velocity_bound_mps: float = _p(
        3.0, "largest speed of the foot during a gap longer than max_gap_s: at the re-alignment "
        "each position axis gets variance (this x gap)^2 / 4 (a displacement uniform in the disc "
        "of that radius)", "m/s", 0.0, 100.0)
    reliable: bool = _p(False, "reliable IMU subscription (lossless replay from a reliable "
                        "publisher; a best-effort driver is then not heard); default best effort",
                        "", read_only=True)


@dataclass
class NodeConfig:
    """ROS-only settings (ignored by the numerical core)."""

    world_frame: str = _p("odom", "world frame of the published pose (ENU, REP-105)", "",
                          read_only=True)
    publish_rate_hz: float = _p(50.0, "pose/odometry publication rate", "Hz", 0.1, 1000.0)
    publish_on_stance: bool = _p(False, "also publish at each stance onset", "")
    path_length: int = _p(2000, "poses kept in ~/path", "", 1, 100000)
    diagnostics_period_s: float = _p(1.0, "diagnostics period", "s", 0.05, 60.0)
    stale_timeout_s: float = _p(0.5, "the IMU stream is stale (diagnostics ERROR) after this "
                                "wall time without a message", "s", 0.01, 60.0)
    publish_tf: bool = _p(True, "broadcast odom -> the child frame on /tf (where tf2_msgs is "
                          "importable)", "")
    hold_between_ticks: bool = _p(True, "between publication ticks take the IMU messages "
                                  "together shortly before the next tick's (fewer wake-ups; "
                                  "~/stance and ~/path up to one publication period later)",
                                  "")


@dataclass
class FramesConfig:
    """ROS frame names (ignored by the numerical core)."""

    body: str = _p("", "child frame of ~/odom and of the TF: empty = the IMU messages' "
                   "header frame_id (imu_link when that is empty too)", "", read_only=True)


SECTIONS = {"imu": ImuConfig, "detector": DetectorConfig, "zupt": ZuptConfig,
            "filter": FilterConfig, "alignment": AlignmentConfig, "input": InputConfig,
            "node": NodeConfig, "frames": FramesConfig}


@dataclass
class NavConfig:
    """Everything the navigator and the node need. ``NavConfig()`` gives the defaults."""

    imu: ImuConfig = field(default_factory=ImuConfig)
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    zupt: ZuptConfig = field(default_factory=ZuptConfig)
    filter: FilterConfig = field(default_factory=FilterConfig)
    alignment: AlignmentConfig = field(default_factory=AlignmentConfig)
    input: InputConfig = field(default_factory=InputConfig)
    node: NodeConfig = field(default_factory=NodeConfig)
    frames: FramesConfig = field(default_factory=FramesConfig)

    def __post_init__(self):
        self.validate()

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def from_flat(cls, values: dict) -> NavConfig:
        """From ``{"imu.gyro_arw_deg_rt_h": 0.2, ...}`` (ROS parameter names)."""
        sections = {name: {} for name in SECTIONS}
        for key, value in values.items():
            section, _, name = key.partition(".")
            if section not in SECTIONS or not name:
                raise ConfigError(f"unknown configuration key {key!r}")
            known = {f.name for f in dataclasses.fields(SECTIONS[section])}
            if name not in known:
                raise ConfigError(f"unknown configuration key {key!r}; {section} has "
                                  f"{sorted(known)}")
            sections[section][name] = value
        built = {}
        for section, kwargs in sections.items():
            typed = {}
            for f in dataclasses.fields(SECTIONS[section]):
                if f.name in kwargs:
                    typed[f.name] = _coerce(f"{section}.{f.name}", kwargs[f.name], f.default)
            built[section] = SECTIONS[section](**typed)
        return cls(**built)

    @classmethod
    def from_dict(cls, tree, node_name: str = NODE_NAME, namespace: str = "/") -> NavConfig:
        """From a nested dict: the ROS form ``{node_name: {ros__parameters: {...}}}`` or bare
        sections ``{imu: {...}, ...}``, with the rules of `node_parameters`."""
        return cls.from_flat(node_parameters(tree, node_name, namespace))

    @classmethod
    def from_yaml(cls, path, node_name: str = NODE_NAME, namespace: str = "/") -> NavConfig:
        """Read a parameter file (``config/zupt.yaml``) with `load_parameter_file`'s rules;
        every error is one ConfigError line starting with the file name."""
        flat = load_parameter_file(path, node_name, namespace)
        try:
            return cls.from_flat(flat)
        except ConfigError as exc:
            raise ConfigError(f"{path}: {exc}") from None

    # -- export -------------------------------------------------------------------------------
    def to_flat(self) -> dict:
        out = {}
        for section in SECTIONS:
            obj = getattr(self, section)
            for f in dataclasses.fields(obj):
                out[f"{section}.{f.name}"] = getattr(obj, f.name)
        return out

    def replace(self, **flat) -> NavConfig:
        """A copy with some keys changed: ``cfg.replace(**{"zupt.sigma_mps": 0.02})``."""
        values = self.to_flat()
        values.update(flat)
        return NavConfig.from_flat(values)

    # -- checks -------------------------------------------------------------------------------
    def validate(self) -> None:
        for key, value in self.to_flat().items():
            meta = schema_entry(key)
            _check_range(key, value, meta)
        if self.imu.gyro_hard_limit_rad_s < self.imu.gyro_range_rad_s:
            raise ConfigError("imu.gyro_hard_limit_rad_s must not be below imu.gyro_range_rad_s "
                              "(samples at full scale are used, flagged clipped)")
        if self.imu.accel_hard_limit_m_s2 < self.imu.accel_range_m_s2:
            raise ConfigError("imu.accel_hard_limit_m_s2 must not be below "
                              "imu.accel_range_m_s2 (samples at full scale are used)")
        if self.alignment.min_rest_s > self.alignment.rest_s:
            raise ConfigError("alignment.min_rest_s must not exceed alignment.rest_s")
        if self.alignment.gravity_min_m_s2 >= self.alignment.gravity_max_m_s2:
            raise ConfigError("alignment.gravity_min_m_s2 must be below "
                              "alignment.gravity_max_m_s2")
        world, body = self.node.world_frame, self.frames.body
        for key, frame, may_be_empty in (("node.world_frame", world, False),
                                         ("frames.body", body, True)):
            if (frame or not may_be_empty) and (
                    not frame or frame != frame.strip() or any(c.isspace() for c in frame)):
                raise ConfigError(f"{key} = {frame!r} must be a non-empty frame id "
                                  "without blanks" + (" (or empty: the IMU's frame_id)"
                                                      if may_be_empty else ""))
        if world == body:
            raise ConfigError(f"node.world_frame and frames.body must differ (both {world!r})")
        if self.zupt.zaru and self.filter.states != 15:
            raise ConfigError("zupt.zaru needs filter.states = 15 (the angular-rate update "
                              "observes the gyro bias, which the 9-state filter does not have)")


def parameter_schema() -> dict:
    """{flat key: dict(default, description, unit, min, max, read_only, choices)}."""
    out = {}
    for section, cls in SECTIONS.items():
        for f in dataclasses.fields(cls):
            out[f"{section}.{f.name}"] = dict(default=f.default, **f.metadata)
    return out


def schema_entry(key: str) -> dict:
    section, _, name = key.partition(".")
    if section not in SECTIONS:
        raise ConfigError(f"unknown configuration key {key!r}")
    for f in dataclasses.fields(SECTIONS[section]):
        if f.name == name:
            return dict(default=f.default, **f.metadata)
    raise ConfigError(f"unknown configuration key {key!r}")


def _coerce(key, value, default):
    """``value`` as the type of ``default``. An int is accepted for a float key; a float with
    no fraction (``1e2``) for an int key; nothing else changes type."""
    if isinstance(default, bool):
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{key} must be true or false, got {_short(value)}")
    if isinstance(default, int):
        if isinstance(value, int) and not isinstance(value, bool):
            if not _INT64_MIN <= value <= _INT64_MAX:
                raise ConfigError(f"{key} = {_short(value)} does not fit a 64-bit integer")
            return value
        if isinstance(value, float) and math.isfinite(value) and value == int(value):
            return int(value)
        raise ConfigError(f"{key} must be an integer, got {_short(value)}")
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key} must be a number, got {_short(value)}")
        try:
            return float(value)
        except OverflowError:
            raise ConfigError(f"{key} = {_short(value)} is too large for a number") from None
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ConfigError(f"{key} must be a string, got {_short(value)}")
        return value
    return value


def _short(value) -> str:
    """repr of a value for an error line, at most 40 characters (a 400-digit int is cut)."""
    text = repr(value)
    return text if len(text) <= 40 else f"{text[:20]}...({len(text)} characters)"


def coerce_value(key: str, value):
    """One value checked against the schema entry of ``key``: its type (with the int / float
    rule of `_coerce`), choices, finiteness and range. Returns the typed value; ConfigError (one
    line naming the key) otherwise. Cross-field rules are `NavConfig.validate`'s."""
    meta = schema_entry(key)
    typed = _coerce(key, value, meta["default"])
    _check_range(key, typed, meta)
    return typed


def _check_range(key, value, meta):
    choices = meta.get("choices")
    if choices is not None and value not in choices:
        raise ConfigError(f"{key} = {value!r} is not one of {list(choices)}")
    if isinstance(value, bool) or isinstance(value, str):
        return
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{key} must be finite, got {value!r}")
    lo, hi, unit = meta.get("min"), meta.get("max"), meta.get("unit") or ""
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise ConfigError(f"{key} = {value!r} {unit} is outside [{lo}, {hi}]".replace("  ", " "))


# -- parameter files --------------------------------------------------------------------------
class _StrictLoader(yaml.SafeLoader):
    """YAML for parameter files: no anchors or aliases (refused while composing, before any
    expansion), no duplicate keys, bounded nesting, and ``1e2`` read as a number as rcl reads
    it (YAML 1.1 needs a dot for a float)."""

    yaml_implicit_resolvers = {k: list(v) for k, v in
                               yaml.SafeLoader.yaml_implicit_resolvers.items()}

    def compose_node(self, parent, index):
        event = self.peek_event()
        if isinstance(event, yaml.AliasEvent) or getattr(event, "anchor", None) is not None:
            mark = event.start_mark
            raise ConfigError(f"line {mark.line + 1}: YAML anchors and aliases (&, *) are "
                              "not accepted in a parameter file")
        self._depth = getattr(self, "_depth", 0) + 1
        try:
            if self._depth > MAX_PARAMETER_FILE_DEPTH:
                raise ConfigError(f"line {event.start_mark.line + 1}: nested deeper than "
                                  f"{MAX_PARAMETER_FILE_DEPTH} levels")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            if not isinstance(key, str):
                raise ConfigError(f"line {key_node.start_mark.line + 1}: key {_short(key)} "
                                  "is not a name")
            if key in seen:
                raise ConfigError(f"line {key_node.start_mark.line + 1}: key {key!r} appears "
                                  "twice")
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


_StrictLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float", re.compile(r"^[-+]?[0-9][0-9_]*[eE][-+]?[0-9]+$"),
    list("-+0123456789"))


def read_parameter_file(path):
    """The YAML tree of a parameter file, or one ConfigError line starting with the path:
    unreadable, larger than `MAX_PARAMETER_FILE_BYTES`, not UTF-8, not YAML, anchors/aliases,
    duplicate keys, empty, or not a mapping."""
    p = Path(path)
    try:
        with open(p, "rb") as fh:
            data = fh.read(MAX_PARAMETER_FILE_BYTES + 1)
    except OSError as exc:
        raise ConfigError(f"cannot read configuration {p}: {exc.strerror or exc}") from None
    if len(data) > MAX_PARAMETER_FILE_BYTES:
        raise ConfigError(f"{p}: larger than {MAX_PARAMETER_FILE_BYTES} bytes; not a "
                          "parameter file")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{p}: not UTF-8 text (byte 0x{data[exc.start]:02x} at offset "
                          f"{exc.start})") from None
    try:
        tree = yaml.load(text, Loader=_StrictLoader)  # noqa: S506 - a SafeLoader subclass
    except ConfigError as exc:
        raise ConfigError(f"{p}: {exc}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{p}: not valid YAML ({' '.join(str(exc).split())})") from None
    except RecursionError:
        raise ConfigError(f"{p}: nested too deeply") from None
    if tree is None:
        raise ConfigError(f"{p}: empty parameter file")
    if not isinstance(tree, dict):
        raise ConfigError(f"{p}: must be a mapping (node name: ros__parameters: ...), got "
                          f"{type(tree).__name__} {_short(tree)}")
    return tree


def load_parameter_file(path, node_name: str = NODE_NAME, namespace: str = "/") -> dict:
    """{flat key: typed value} of the node's parameters in a file (`read_parameter_file`,
    then `node_parameters`); every key is checked alone (type, choices, range), cross-field
    rules are left to `NavConfig.validate` (a later file or ``-p`` may complete them)."""
    tree = read_parameter_file(path)
    try:
        return node_parameters(tree, node_name, namespace)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def _ros_entries(tree, prefix, out):
    """(node path, ros__parameters value) of every entry of a ROS parameter tree."""
    for key, value in tree.items():
        name = f"{prefix}/{str(key).strip('/')}"
        if not isinstance(value, dict):
            raise ConfigError(f"{name.lstrip('/')} must hold ros__parameters, got "
                              f"{_short(value)}")
        for sub, sub_value in value.items():
            if sub == "ros__parameters":
                out.append((name, sub_value))
            elif isinstance(sub_value, dict):
                _ros_entries({sub: sub_value}, name, out)
            else:
                raise ConfigError(f"{name.lstrip('/')}: unexpected key {sub!r} (expected "
                                  "ros__parameters)")
    return out


def _has_ros_parameters(tree) -> bool:
    return isinstance(tree, dict) and any(
        k == "ros__parameters" or _has_ros_parameters(v) for k, v in tree.items())


def node_parameters(tree, node_name: str = NODE_NAME, namespace: str = "/") -> dict:
    """{flat key: typed value} from a parameter tree, the one set of rules of every loader.

    ROS form (``zupt_node: ros__parameters: {...}``, also ``/ns: zupt_node:``, ``/**``): the
    entries naming this node (fnmatch, ``**`` as ``*``) are merged in order, other nodes'
    entries are left to them; none for this node, or a null or scalar ``ros__parameters``, is
    an error. Bare form: the sections themselves. Keys nest or use dots; `ROS_NODE_PARAMETERS`
    are skipped; an unknown section or key is an error naming it; each value goes through
    `coerce_value`."""
    if not isinstance(tree, dict):
        raise ConfigError(f"configuration must be a mapping, got {_short(tree)}")
    if _has_ros_parameters(tree):
        fqn = f"{namespace.rstrip('/')}/{node_name}"
        entries = _ros_entries(tree, "", [])
        mine = [(n, v) for n, v in entries if fnmatch.fnmatchcase(fqn, n.replace("**", "*"))]
        if not mine:
            names = ", ".join(sorted({n.lstrip("/") for n, _ in entries}))
            raise ConfigError(f"no parameters for {fqn} (the file is for {names})")
        trees = []
        for name, params in mine:
            if not isinstance(params, dict):
                raise ConfigError(f"{name.lstrip('/')}: ros__parameters must be a mapping of "
                                  f"parameters, got {_short(params)}")
            trees.append(params)
    else:
        trees = [tree]
    flat = {}

    def walk(prefix, node):
        for k, v in node.items():
            key = f"{prefix}.{k}" if prefix else str(k)
            if isinstance(v, dict):
                walk(key, v)
            else:
                flat[key] = v
    for t in trees:
        walk("", t)
    out = {}
    for key, value in flat.items():
        if key in ROS_NODE_PARAMETERS or key.startswith(ROS_NODE_PARAMETER_PREFIXES):
            continue
        section, _, name = key.partition(".")
        if section not in SECTIONS:
            raise ConfigError(f"unknown configuration key {key!r} (sections: "
                              f"{', '.join(SECTIONS)})")
        known = [f.name for f in dataclasses.fields(SECTIONS[section])]
        if name not in known:
            raise ConfigError(f"unknown configuration key {key!r}; {section} has "
                              f"{', '.join(known)}")
        out[key] = coerce_value(key, value)
    return out



def default_yaml(node_name: str = "/**") -> str:
    """The defaults as a ROS 2 parameter file, each key commented with unit and meaning; keyed
    ``/**`` (every node name, so a renamed node such as left_foot keeps its parameters)."""
    key = f'"{node_name}"' if node_name.startswith(("/", "*")) else node_name
    lines = [f"{key}:", "  ros__parameters:"]
    for section, cls in SECTIONS.items():
        lines.append(f"    {section}:")
        for f in dataclasses.fields(cls):
            meta = f.metadata
            value = f.default
            if isinstance(value, bool):
                text = "true" if value else "false"
            elif isinstance(value, str):
                text = f'"{value}"'
            else:
                text = repr(value)
            unit = f" [{meta['unit']}]" if meta.get("unit") else ""
            ro = " (read-only)" if meta.get("read_only") else ""
            lines.append(f"      # {meta['description']}{unit}{ro}")
            lines.append(f"      {f.name}: {text}")
    return "\n".join(lines) + "\n"
