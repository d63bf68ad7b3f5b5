"""Foot-mounted IMU simulator with exact truth (ROS-free core; bag writing is delegated).

Frames and units: navigation frame NED (x north, y east, z down), metres, seconds. The foot frame
is x forward, y right, z down (level foot = identity attitude, heading = yaw).
Default gait: 1.1 s stride period, half of it stance, 1.4 m strides (1.27 m/s). The sensor frame is
the foot frame rotated by a fixed mounting rotation, so any mounting can be simulated.
`GAITS` holds walk, fast walk, jog and run presets (stride period 0.72-1.1 s, stance 22-50 %,
1.27-4.0 m/s) with heel-strike impacts and a foot that is never perfectly still at stance.

A walk is a sequence of gait cycles. Each cycle: the foot rests (stance) for ``stance_s``, then
swings to the next footfall in ``stride_period_s - stance_s``. During the swing the horizontal
position follows a 7th-order blend, the foot lifts and pitches with profiles whose first three
derivatives vanish at both ends, so velocity, acceleration and jerk are continuous and exactly
zero during stance. The heading turns smoothly between footfalls. Angular rate and specific
force are computed analytically (no numerical differentiation), so a noise-free simulation is exact
up to the sample rate.

Optional realism, each with exact truth (all profiles are bumps flat to third order, so motion
stays smooth): a heel-strike impact (a vertical rebound of ``impact_s`` at the start of each
stance after a swing, peak specific force change ``impact_peak_m_s2``; the foot moves then, so
the truth ``stance`` starts after it), and residual stance motion (the foot rocks in pitch with
peak rate ``stance_rate_rad_s`` and slides forward and back with peak speed ``stance_speed_mps``;
truth velocity is then not zero during stance). Measurements can be clipped at a sensor range
(``gyro_range_rad_s``, ``accel_range_m_s2``, per axis), and a recording can start in motion,
mid-swing of the first stride (``start_in_motion``, no initial rest). With ``roll_lever_m`` = h
the IMU sits h above the point the foot rolls about (rigid foot: its truth adds omega x r and
alpha x r + omega x (omega x r), r = h up_b), so the stance roll moves it while the foot stands.

Noise model (continuous-time densities, as on a datasheet after `units`): white gyro noise of
density ``arw_rad_per_sqrt_s`` and white accelerometer noise ``vrw_m_s_per_sqrt_s`` give per-sample
sigmas density * sqrt(rate_hz); optional constant biases and bias random walks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from zupt_ros.core.so3 import dcm_to_quaternion, euler_to_dcm
from zupt_ros.core.units import STANDARD_GRAVITY_M_S2


@dataclass
class GaitSpec:
    """Gait timing and geometry.

    stride_period_s: one full gait cycle of the instrumented foot (s).
    stance_s: the part of it the foot is still (s).
    stride_length_m: horizontal distance between consecutive footfalls of the same foot (m).
    foot_lift_m: peak vertical lift during swing (m).
    swing_pitch_rad: peak pitch amplitude during swing (rad, toe-off up then heel-strike).
    impact_peak_m_s2: peak specific-force change of the heel-strike rebound (0: none).
    impact_s: duration of that rebound (s), part of the stance phase (at most 40 % of it).
    stance_rate_rad_s: peak pitch rate of the foot's residual rocking during stance.
    stance_speed_mps: peak forward speed of the foot's residual slide during stance.
    roll_lever_m: height h of the IMU above the point the foot rolls about (m; 0: the IMU is
        at that point). The IMU sits at r = h up_b on the rigid foot, so its motion adds
        omega x r to the velocity (the foot's stance roll moves it by about h omega per second
        while the foot stands) and alpha x r + omega x (omega x r) to the acceleration.
    """

    stride_period_s: float = 1.1
    stance_s: float = 0.55
    stride_length_m: float = 1.4
    foot_lift_m: float = 0.12
    swing_pitch_rad: float = math.radians(30.0)
    impact_peak_m_s2: float = 0.0
    impact_s: float = 0.03
    stance_rate_rad_s: float = 0.0
    stance_speed_mps: float = 0.0
    roll_lever_m: float = 0.0

    @property
    def swing_s(self) -> float:
        return self.stride_period_s - self.stance_s

    @property
    def mean_speed_mps(self) -> float:
        return self.stride_length_m / self.stride_period_s


#: Gait presets: stride period, stance, stride length (speed = length / period), lift, swing pitch,
#: heel-strike impact and residual stance motion growing with speed (foot IMU literature: stance
#: floor about 5 deg/s walking, 20 deg/s running; impacts 3-10 g).
GAITS = {
    "walk": GaitSpec(1.1, 0.55, 1.4, 0.12, math.radians(30.0), impact_peak_m_s2=30.0,
                     stance_rate_rad_s=math.radians(5.0), stance_speed_mps=0.01),
    "fast_walk": GaitSpec(0.9, 0.36, 1.6, 0.14, math.radians(40.0), impact_peak_m_s2=50.0,
                          stance_rate_rad_s=math.radians(10.0), stance_speed_mps=0.02),
    "jog": GaitSpec(0.8, 0.24, 2.0, 0.16, math.radians(50.0), impact_peak_m_s2=70.0,
                    stance_rate_rad_s=math.radians(20.0), stance_speed_mps=0.03),
    "run": GaitSpec(0.72, 0.16, 2.88, 0.2, math.radians(60.0), impact_peak_m_s2=100.0,
                    impact_s=0.025, stance_rate_rad_s=math.radians(30.0),
                    stance_speed_mps=0.04),
}


@dataclass
class ImuNoise:
    """IMU error model in SI (see `units` for datasheet conversions)."""

    arw_rad_per_sqrt_s: float = 0.0
    vrw_m_s_per_sqrt_s: float = 0.0
    gyro_bias_rad_s: tuple = (0.0, 0.0, 0.0)
    accel_bias_m_s2: tuple = (0.0, 0.0, 0.0)
    gyro_bias_rw_rad_s_per_sqrt_s: float = 0.0
    accel_bias_rw_m_s2_per_sqrt_s: float = 0.0
    #: M (3x3, unitless, rows = sensor axes): the gyro reads (I + M) w; diagonal = scale-factor
    #: errors, off-diagonal = misalignment / cross-axis sensitivity (datasheets: 0.1-3 % and
    #: 1-2 % for consumer MEMS before calibration). Empty = none.
    gyro_scale_misalignment: tuple = ()
    #: e: a scale error of the rate about the NED vertical alone, as `ekf.ZuptEkf` models the
    #: gyro scale error (a turn of dpsi is measured as (1 + e) dpsi, whatever the sensor's tilt
    #: during the turn): the gyro reads w + e (u . w) u, u the vertical in the sensor frame.
    #: Unitless; 0 = none.
    heading_rate_scale: float = 0.0
    #: e_k, one per stride (gait cycle k: its stance then its swing, where the foot turns):
    #: added to ``heading_rate_scale`` within that stride (the filter's stride-to-stride part).
    #: Empty = none; strides beyond its length get none.
    heading_rate_scale_per_stride: tuple = ()


def noise_from_model(imu, rng, gyro_scale_sigma: float = 0.0) -> ImuNoise:
    """IMU errors drawn from a configured model (``imu``: an `ImuConfig`, SI attributes): ARW
    and VRW, constant biases drawn from their priors (gyro rad/s, then accelerometer m/s^2,
    three each, from ``rng``), the bias random walks and, for ``gyro_scale_sigma`` > 0, a
    constant gyro scale / misalignment matrix M of entries N(0, sigma^2) drawn after them."""
    return ImuNoise(
        imu.arw_rad_per_sqrt_s, imu.vrw_m_s_per_sqrt_s,
        gyro_bias_rad_s=tuple(rng.normal(0, imu.gyro_bias_sigma_rad_s, 3)),
        accel_bias_m_s2=tuple(rng.normal(0, imu.accel_bias_sigma_m_s2, 3)),
        gyro_bias_rw_rad_s_per_sqrt_s=imu.gyro_bias_rw_rad_s_per_sqrt_s,
        accel_bias_rw_m_s2_per_sqrt_s=imu.accel_bias_rw_m_s2_per_sqrt_s,
        gyro_scale_misalignment=(tuple(rng.normal(0.0, gyro_scale_sigma, 9))
                                 if gyro_scale_sigma > 0.0 else ()))


@dataclass
class SimulatedWalk:
    """Samples and exact truth. Arrays have N rows, one per sample time ``t_s``.

    gyro_rad_s, accel_m_s2: sensor-frame measurements (specific force, +g up at rest).
    position_m, velocity_mps: truth in NED. attitude_q_wxyz: truth C_bn of the sensor frame.
    stance: True where the foot is exactly still.
    """

    t_s: np.ndarray
    gyro_rad_s: np.ndarray
    accel_m_s2: np.ndarray
    position_m: np.ndarray
    velocity_mps: np.ndarray
    attitude_q_wxyz: np.ndarray
    stance: np.ndarray
    rate_hz: float
    gait: GaitSpec
    noise: ImuNoise
    gravity_m_s2: float
    footfalls_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    attitude_dcm: np.ndarray | None = None  # (N,3,3) truth C_bn of the sensor
    specific_force_nav_m_s2: np.ndarray | None = None  # (N,3) truth specific force, NED
    true_gyro_rad_s: np.ndarray | None = None  # (N,3) noise-free angular rate, sensor frame

    def distance_m(self) -> float:
        """Horizontal path length of the truth."""
        d = np.diff(self.position_m[:, :2], axis=0)
        return float(np.sum(np.hypot(d[:, 0], d[:, 1])))


def _blend(tau):
    """Smooth 0 -> 1 blend s(tau) = 35 tau^4 - 84 tau^5 + 70 tau^6 - 20 tau^7 and its first two
    derivatives w.r.t. tau. Velocity, acceleration and jerk vanish at both ends, as for a real
    foot, so the motion has no jerk discontinuity at toe-off or heel-strike."""
    t2 = tau * tau
    t3 = t2 * tau
    s = t2 * t2 * (35 - 84 * tau + 70 * t2 - 20 * t3)
    ds = 140 * t3 * (1 - tau) ** 3
    dds = 420 * t2 * (1 - tau) ** 2 * (1 - 2 * tau)
    return s, ds, dds


def _bump(tau):
    """256 tau^4 (1 - tau)^4 (peak 1 at 0.5) and its first two derivatives; flat to 3rd order."""
    u = tau * (1 - tau)
    du = 1 - 2 * tau
    b = 256 * u**4
    db = 1024 * u**3 * du
    ddb = 3072 * u**2 * du**2 - 2048 * u**3
    return b, db, ddb


def _bump_extremes():
    tau = np.linspace(0.0, 1.0, 20001)
    _, db, ddb = _bump(tau)
    return float(np.abs(db).max()), float(np.abs(ddb).max())


_BUMP_DB_MAX, _BUMP_DDB_MAX = _bump_extremes()  # max |b'|, max |b''| over tau in [0, 1]

_PITCH_PEAK = 3.0 * math.sqrt(3.0) / 16.0  # max of sin^3(pi tau) cos(pi tau), at tau = 1/3


def _pitch_profile(tau):
    """Swing pitch shape -sin^3(pi tau) cos(pi tau) / peak: toe-off (nose down) then heel-strike
    (nose up), peak magnitude 1. Angular rate and angular acceleration start and end at zero (a
    real foot's rotation is smooth), and the rate then rises quickly."""
    a = math.pi * tau
    s, c = np.sin(a), np.cos(a)
    p = -(s**3 * c) / _PITCH_PEAK
    dp = -math.pi * (3 * s * s * c * c - s**4) / _PITCH_PEAK
    ddp = -math.pi**2 * (6 * s * c**3 - 10 * s**3 * c) / _PITCH_PEAK
    return p, dp, ddp


def _add_lever(h_m, c_foot, yaw, yaw_rate, yaw_acc, pitch_rate, pitch_acc, pos, vel, acc):
    """Move the truth (in place) from the point the foot rolls about to the IMU h_m above it on
    the rigid foot: r = h up_b = -h C_bn e_z (NED, the foot's z is down), v += omega x r,
    a += alpha x r + omega x (omega x r), with, for C_bn = Rz(yaw) Ry(pitch), the NED rates
    omega = yaw' e_z + pitch' Rz e_y and alpha = yaw'' e_z + pitch'' Rz e_y + yaw' pitch'
    e_z x Rz e_y (Rz e_y = (-sin yaw, cos yaw, 0)). Positions are shifted by h e_z, so a level
    foot's IMU is where the pivot would be (the ground lies h below it)."""
    cy, sy = np.cos(yaw), np.sin(yaw)
    r = -h_m * c_foot[:, :, 2]
    omega = np.stack([-pitch_rate * sy, pitch_rate * cy, yaw_rate], axis=1)
    alpha = np.stack([-pitch_acc * sy - yaw_rate * pitch_rate * cy,
                      pitch_acc * cy - yaw_rate * pitch_rate * sy, yaw_acc], axis=1)
    v_lever = np.cross(omega, r)
    pos += r
    pos[:, 2] += h_m
    vel += v_lever
    acc += np.cross(alpha, r) + np.cross(omega, v_lever)


def straight_footfalls(n_strides: int, stride_length_m: float, heading_rad: float = 0.0):
    """Footfall positions (n+1, 2) NED and headings (n+1,) of a straight walk."""
    d = np.arange(n_strides + 1) * stride_length_m
    xy = np.stack([d * math.cos(heading_rad), d * math.sin(heading_rad)], axis=1)
    return xy, np.full(n_strides + 1, heading_rad)


def loop_footfalls(n_strides: int, stride_length_m: float, clockwise: bool = True):
    """Footfalls of a closed loop: a regular polygon of n strides (a circle), starting at the
    origin heading north (yaw 0) and ending at the origin. Returns (n+1, 2) NED and headings.
    """
    n = max(int(n_strides), 4)
    turn = 2 * math.pi / n
    radius = stride_length_m / (2 * math.sin(turn / 2))
    # Vertex k on a circle through the origin; chord k (vertex k -> k+1) heads k*turn.
    ang = np.arange(n + 1) * turn - turn / 2
    xy = np.stack([radius * (np.sin(ang) + math.sin(turn / 2)),
                   radius * (math.cos(turn / 2) - np.cos(ang))], axis=1)
    headings = np.concatenate([[0.0], np.arange(n) * turn])
    if not clockwise:
        xy[:, 1] *= -1.0
        headings = -headings
    xy[-1] = 0.0
    return xy, headings


def figure_eight_footfalls(n_strides: int, stride_length_m: float):
    """Footfalls of a figure-eight: a clockwise loop of n/2 strides, then a counter-clockwise
    one of n/2, both through the origin heading north. Returns (n+1, 2) NED and headings."""
    half = max(int(n_strides) // 2, 4)
    xy1, h1 = loop_footfalls(half, stride_length_m, clockwise=True)
    xy2, h2 = loop_footfalls(half, stride_length_m, clockwise=False)
    return np.concatenate([xy1, xy2[1:]]), np.concatenate([h1, h2[1:]])


def simulate_walk(
    duration_s: float | None = None,
    *,
    n_strides: int | None = None,
    rate_hz: float = 100.0,
    gait: GaitSpec | None = None,
    noise: ImuNoise | None = None,
    path: str = "straight",
    heading_rad: float = 0.0,
    initial_rest_s: float = 2.0,
    final_rest_s: float = 1.0,
    mounting_rpy_rad: tuple = (0.0, 0.0, 0.0),
    gravity_m_s2: float = STANDARD_GRAVITY_M_S2,
    seed: int | None = 0,
    gyro_range_rad_s: float | None = None,
    accel_range_m_s2: float | None = None,
    start_in_motion: bool = False,
) -> SimulatedWalk:
    """Simulate a walk (``path`` 'straight' along ``heading_rad``, 'loop' closing at the start,
    or 'figure8': two loops turning opposite ways, `figure_eight_footfalls`).

    Give either ``duration_s`` (walking time after the initial rest; whole strides are used)
    or ``n_strides``. ``gait`` is a `GaitSpec` or a `GAITS` name. Returns samples at
    t = k / rate_hz with exact truth; with ``start_in_motion`` the samples before mid-swing of
    the first stride are left out (no initial rest; t starts there). The ranges clip each
    measured axis (after noise) as a saturating sensor does.
    """
    if isinstance(gait, str):
        if gait not in GAITS:
            raise ValueError(f"unknown gait {gait!r}; one of {sorted(GAITS)}")
        gait = GAITS[gait]
    gait = gait or GaitSpec()
    noise = noise or ImuNoise()
    if gait.stance_s <= 0 or gait.swing_s <= 0:
        raise ValueError("gait needs 0 < stance_s < stride_period_s")
    if n_strides is None:
        if duration_s is None:
            raise ValueError("give duration_s or n_strides")
        n_strides = max(1, int(round(duration_s / gait.stride_period_s)))
    if path == "straight":
        xy, headings = straight_footfalls(n_strides, gait.stride_length_m, heading_rad)
    elif path == "loop":
        xy, headings = loop_footfalls(n_strides, gait.stride_length_m)
        n_strides = len(xy) - 1
    elif path == "figure8":
        xy, headings = figure_eight_footfalls(n_strides, gait.stride_length_m)
        n_strides = len(xy) - 1
    else:
        raise ValueError(f"unknown path {path!r}; use 'straight', 'loop' or 'figure8'")

    # Timeline: initial rest, then per stride: stance then swing; then a last stance + final rest.
    walk_start = initial_rest_s
    t_end = walk_start + n_strides * gait.stride_period_s + gait.stance_s + final_rest_s
    n_samples = int(math.floor(t_end * rate_hz)) + 1
    t = np.arange(n_samples) / rate_hz

    pos = np.zeros((n_samples, 3))
    vel = np.zeros((n_samples, 3))
    acc = np.zeros((n_samples, 3))
    yaw = np.zeros(n_samples)
    yaw_rate = np.zeros(n_samples)
    pitch = np.zeros(n_samples)
    pitch_rate = np.zeros(n_samples)
    yaw_acc = np.zeros(n_samples)  # angular accelerations, for the IMU's lever (roll_lever_m)
    pitch_acc = np.zeros(n_samples)
    stance = np.ones(n_samples, dtype=bool)

    # Default: at footfall 0 before the walk.
    pos[:, :2] = xy[0]
    yaw[:] = headings[0]
    rel = t - walk_start
    # (the tiny offset keeps sample times that fall exactly on a cycle boundary in one cycle)
    cycle = np.floor(rel / gait.stride_period_s + 1e-9).astype(int)
    phase = rel - cycle * gait.stride_period_s
    # cycle never decreases with t: the samples of cycle k are rows bounds[k]:bounds[k + 1]
    bounds = np.searchsorted(cycle, np.arange(n_strides + 2))

    def in_cycle(k: int, keep) -> np.ndarray:
        """Row indices of cycle k whose phase passes ``keep``."""
        lo, hi = bounds[k], bounds[k + 1]
        return lo + np.flatnonzero(keep(phase[lo:hi]))

    for k in range(n_strides):
        # Stance part of cycle k: at footfall k.
        st = in_cycle(k, lambda ph: ph < gait.stance_s)
        pos[st, :2] = xy[k]
        yaw[st] = headings[k]
        sw = in_cycle(k, lambda ph: ph >= gait.stance_s)
        tau = (phase[sw] - gait.stance_s) / gait.swing_s
        stance[sw] = False
        s, ds, dds = _blend(tau)
        T = gait.swing_s
        d_xy = xy[k + 1] - xy[k]
        pos[sw, :2] = xy[k] + s[:, None] * d_xy
        vel[sw, :2] = (ds / T)[:, None] * d_xy
        acc[sw, :2] = (dds / T**2)[:, None] * d_xy
        b, db, ddb = _bump(tau)
        pos[sw, 2] = -gait.foot_lift_m * b
        vel[sw, 2] = -gait.foot_lift_m * db / T
        acc[sw, 2] = -gait.foot_lift_m * ddb / T**2
        dpsi = math.remainder(headings[k + 1] - headings[k], 2 * math.pi)
        yaw[sw] = headings[k] + s * dpsi
        yaw_rate[sw] = ds / T * dpsi
        yaw_acc[sw] = dds / T**2 * dpsi
        p, dp, ddp = _pitch_profile(tau)
        pitch[sw] = gait.swing_pitch_rad * p
        pitch_rate[sw] = gait.swing_pitch_rad * dp / T
        pitch_acc[sw] = gait.swing_pitch_rad * ddp / T**2
    after = cycle >= n_strides
    pos[after, :2] = xy[-1]
    yaw[after] = headings[-1]
    # Heel-strike impact at the end of every swing, residual motion in every stance after one.
    t_imp = min(gait.impact_s, 0.4 * gait.swing_s) if gait.impact_peak_m_s2 > 0 else 0.0
    for k in range(n_strides):
        if t_imp <= 0:
            break
        hit = in_cycle(k, lambda ph: ph >= gait.stride_period_s - t_imp)
        b, db, ddb = _bump((phase[hit] - (gait.stride_period_s - t_imp)) / t_imp)
        height = gait.impact_peak_m_s2 * t_imp**2 / _BUMP_DDB_MAX  # a rebound up (NED -z)
        pos[hit, 2] -= height * b
        vel[hit, 2] -= height * db / t_imp
        acc[hit, 2] -= height * ddb / t_imp**2
    if gait.stance_rate_rad_s > 0:
        # The foot rolls heel to toe at a constant pitch rate through every stance (from +R to
        # -R), and back during the swing (quintic Hermite: value and rate match at both ends,
        # angular acceleration zero there), so it never stops turning while it stands.
        roll = 0.5 * gait.stance_rate_rad_s * gait.stance_s
        slope = -gait.stance_rate_rad_s * gait.swing_s  # d(pitch)/d(tau) at both swing ends
        walking = (rel >= 0) & (cycle <= n_strides)
        st_all = walking & (phase < gait.stance_s)
        pitch[rel < 0] += roll
        pitch[st_all] += roll - gait.stance_rate_rad_s * phase[st_all]
        pitch_rate[st_all] -= gait.stance_rate_rad_s
        pitch[(cycle > n_strides) | ((cycle == n_strides) & ~st_all)] -= roll
        sw_all = walking & (cycle < n_strides) & ~st_all
        tau = (phase[sw_all] - gait.stance_s) / gait.swing_s
        t2, t3 = tau * tau, tau**3
        h0 = 1 - 10 * t3 + 15 * t2 * t2 - 6 * t3 * t2
        h1 = tau - 6 * t3 + 8 * t2 * t2 - 3 * t3 * t2
        h4 = -4 * t3 + 7 * t2 * t2 - 3 * t3 * t2
        h5 = 10 * t3 - 15 * t2 * t2 + 6 * t3 * t2
        d0 = -30 * t2 + 60 * t3 - 30 * t2 * t2
        d1 = 1 - 18 * t2 + 32 * t3 - 15 * t2 * t2
        d4 = -12 * t2 + 28 * t3 - 15 * t2 * t2
        pitch[sw_all] += -roll * h0 + slope * (h1 + h4) + roll * h5
        pitch_rate[sw_all] += (-roll * d0 + slope * (d1 + d4) - roll * d0) / gait.swing_s
        dd0 = -60 * tau + 180 * t2 - 120 * t3  # second derivatives (h5'' = -h0'')
        dd1 = -36 * tau + 96 * t2 - 60 * t3
        dd4 = -24 * tau + 84 * t2 - 60 * t3
        pitch_acc[sw_all] += (-2 * roll * dd0 + slope * (dd1 + dd4)) / gait.swing_s**2
    for k in range(1, n_strides + 1):
        if gait.stance_speed_mps <= 0:
            break
        idx = in_cycle(k, lambda ph: ph < gait.stance_s)
        b, db, ddb = _bump(phase[idx] / gait.stance_s)
        # a small forward slide and back: the sensor is not quite still either
        slide = gait.stance_speed_mps * gait.stance_s / _BUMP_DB_MAX
        u = np.array([math.cos(headings[k]), math.sin(headings[k])])
        pos[idx, :2] += (slide * b)[:, None] * u
        vel[idx, :2] += (slide * db / gait.stance_s)[:, None] * u
        acc[idx, :2] += (slide * ddb / gait.stance_s**2)[:, None] * u
    # Foot attitude (roll 0): C_bn = Rz(yaw) Ry(pitch). Body rate for Z-Y-X with roll = 0.
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    c_foot = np.zeros((n_samples, 3, 3))
    c_foot[:, 0, 0] = cy * cp
    c_foot[:, 0, 1] = -sy
    c_foot[:, 0, 2] = cy * sp
    c_foot[:, 1, 0] = sy * cp
    c_foot[:, 1, 1] = cy
    c_foot[:, 1, 2] = sy * sp
    c_foot[:, 2, 0] = -sp
    c_foot[:, 2, 1] = 0.0
    c_foot[:, 2, 2] = cp
    omega_foot = np.stack([-yaw_rate * sp, pitch_rate, yaw_rate * cp], axis=1)
    if gait.roll_lever_m > 0:
        _add_lever(gait.roll_lever_m, c_foot, yaw, yaw_rate, yaw_acc, pitch_rate, pitch_acc,
                   pos, vel, acc)

    c_mount = euler_to_dcm(*mounting_rpy_rad)  # sensor -> foot
    c_sensor = c_foot @ c_mount
    omega_sensor = omega_foot @ c_mount  # (C_mount^T omega)^T
    gravity_n = np.array([0.0, 0.0, gravity_m_s2])
    f_nav = acc - gravity_n
    f_sensor = np.einsum("nji,nj->ni", c_sensor, f_nav)

    rng = np.random.default_rng(seed)
    gyro = omega_sensor.copy()
    if len(noise.gyro_scale_misalignment):
        gyro += omega_sensor @ np.asarray(noise.gyro_scale_misalignment, float).reshape(3, 3).T
    if noise.heading_rate_scale or len(noise.heading_rate_scale_per_stride):
        scale = np.full(n_samples, float(noise.heading_rate_scale))
        per_stride = np.asarray(noise.heading_rate_scale_per_stride, float)
        inside = (cycle >= 0) & (cycle < len(per_stride))
        scale[inside] += per_stride[cycle[inside]]
        up = c_sensor[:, 2, :]  # the NED vertical in the sensor frame (row 3 of C_bn)
        gyro += (scale * np.einsum("ni,ni->n", up, omega_sensor))[:, None] * up
    accel = f_sensor.copy()
    root_rate = math.sqrt(rate_hz)
    if noise.arw_rad_per_sqrt_s > 0:
        gyro += rng.standard_normal(gyro.shape) * noise.arw_rad_per_sqrt_s * root_rate
    if noise.vrw_m_s_per_sqrt_s > 0:
        accel += rng.standard_normal(accel.shape) * noise.vrw_m_s_per_sqrt_s * root_rate
    gyro += np.asarray(noise.gyro_bias_rad_s, float)
    accel += np.asarray(noise.accel_bias_m_s2, float)
    if noise.gyro_bias_rw_rad_s_per_sqrt_s > 0:
        steps = rng.standard_normal(gyro.shape) * noise.gyro_bias_rw_rad_s_per_sqrt_s / root_rate
        gyro += np.cumsum(steps, axis=0)
    if noise.accel_bias_rw_m_s2_per_sqrt_s > 0:
        steps = rng.standard_normal(accel.shape) * noise.accel_bias_rw_m_s2_per_sqrt_s / root_rate
        accel += np.cumsum(steps, axis=0)
    if gyro_range_rad_s is not None:
        gyro = np.clip(gyro, -gyro_range_rad_s, gyro_range_rad_s)
    if accel_range_m_s2 is not None:
        accel = np.clip(accel, -accel_range_m_s2, accel_range_m_s2)
    first = 0
    if start_in_motion:
        first = int(np.searchsorted(t, walk_start + gait.stance_s + 0.5 * gait.swing_s))
    if first:
        keep = slice(first, None)
        t, gyro, accel, pos, vel = t[keep], gyro[keep], accel[keep], pos[keep], vel[keep]
        stance, c_sensor, f_nav = stance[keep], c_sensor[keep], f_nav[keep]
        omega_sensor = omega_sensor[keep]

    walk = SimulatedWalk(
        t_s=t, gyro_rad_s=gyro, accel_m_s2=accel, position_m=pos, velocity_mps=vel,
        attitude_q_wxyz=dcm_to_quaternion(c_sensor), stance=stance, rate_hz=float(rate_hz),
        gait=gait, noise=noise, gravity_m_s2=gravity_m_s2, footfalls_m=xy,
        attitude_dcm=c_sensor, specific_force_nav_m_s2=f_nav, true_gyro_rad_s=omega_sensor,
    )
    return walk


def gait_cycle_profile(rate_hz: float, gait: GaitSpec | None = None, gravity_m_s2: float =
                       STANDARD_GRAVITY_M_S2):
    """One gait cycle of a straight walk north, sampled at ``rate_hz``.

    Returns (t_s (M,), specific_force_nav_m_s2 (M, 3) NED, stance (M,) bool), starting at the
    first stance sample of the cycle. This is the input of the exact covariance predictor.
    """
    gait = gait or GaitSpec()
    walk = simulate_walk(n_strides=3, rate_hz=rate_hz, gait=gait, initial_rest_s=0.0,
                         final_rest_s=0.0, gravity_m_s2=gravity_m_s2, seed=None)
    m = int(round(gait.stride_period_s * rate_hz))
    start = int(round(gait.stride_period_s * rate_hz))  # second cycle: away from the ends
    sl = slice(start, start + m)
    return walk.t_s[sl] - walk.t_s[start], walk.specific_force_nav_m_s2[sl], walk.stance[sl]


def with_stance_velocity(walk: SimulatedWalk, rng, sigma_mps: float, correlation_s: float,
                         common_sigma_mps: float = 0.0) -> SimulatedWalk:
    """A copy of ``walk`` whose foot is not still in stance: the residual stance velocity the
    15-state filter models (`ekf.ZuptEkf.zero_velocity_update`), made real in the truth, so a
    ZUPT that measures zero sees it (no measurement z handed to the filter).

    Per stance (a run of ``walk.stance`` after the initial rest, which stays still for the
    alignment): knots at its first sample and every m-th after, m = round(correlation_s *
    rate) >= 2 (the filter's ZUPT decimation), each of velocity (NED, m/s) N(0, sigma^2) per
    axis plus one N(0, common^2) per axis common to the stance (from ``rng``: the knots'
    draws, then the common one, stance by stance). The velocity ramps from 0 over the m
    samples before the stance, from knot to knot, holds after the last knot to the stance's
    end, and ramps back to 0 over the m samples after it. Realised as specific force: the
    velocity change between two neighbouring anchors (knots, or zero ends) is a constant
    acceleration on the samples strictly between them, so the trapezoid of the samples, as
    the filter integrates them, meets every anchor exactly; truth velocity and position are
    that trapezoid (and of it). The accelerometer readings get C_bn^T a (noise unchanged)."""
    rate = walk.rate_hz
    m = int(round(correlation_s * rate))
    if m < 2:
        raise ValueError(f"correlation_s * rate_hz must round to >= 2 samples, got {m}")
    n = len(walk.t_s)
    dt = 1.0 / rate
    st = walk.stance.astype(int)
    starts = np.flatnonzero(np.diff(st, prepend=0) == 1)
    ends = np.flatnonzero(np.diff(st, append=0) == -1)  # inclusive
    anchors_k, anchors_v = [], []
    for a, b in zip(starts, ends, strict=True):
        if a == 0:
            continue  # the initial rest: the alignment's, the foot still
        knots = np.arange(a, b + 1, m)
        v = rng.normal(0.0, sigma_mps, (len(knots), 3)) if sigma_mps > 0 else np.zeros(
            (len(knots), 3))
        if common_sigma_mps > 0:
            v = v + rng.normal(0.0, common_sigma_mps, 3)
        ks = [max(a - m, 0), *knots.tolist()]
        vs = [np.zeros(3), *v]
        if b > knots[-1]:
            ks.append(b)
            vs.append(v[-1])
        if b + m < n:
            ks.append(b + m)
            vs.append(np.zeros(3))
        anchors_k.extend(ks)
        anchors_v.extend(vs)
    acc = np.zeros((n, 3))
    for (k0, v0), (k1, v1) in zip(zip(anchors_k[:-1], anchors_v[:-1], strict=True),
                                  zip(anchors_k[1:], anchors_v[1:], strict=True), strict=True):
        if k1 - k0 >= 2:
            acc[k0 + 1:k1] = (v1 - v0) / ((k1 - k0 - 1) * dt)
    vel = np.zeros((n, 3))
    vel[1:] = np.cumsum(0.5 * (acc[1:] + acc[:-1]) * dt, axis=0)
    pos = np.zeros((n, 3))
    pos[1:] = np.cumsum(0.5 * (vel[1:] + vel[:-1]) * dt, axis=0)
    c = walk.attitude_dcm
    if np.any(np.diff(anchors_k) <= 0):
        raise ValueError("stances closer than 2 m samples: the velocity ramps would overlap")
    return replace(
        walk, accel_m_s2=walk.accel_m_s2 + np.einsum("nji,nj->ni", c, acc),
        velocity_mps=walk.velocity_mps + vel, position_m=walk.position_m + pos,
        specific_force_nav_m_s2=walk.specific_force_nav_m_s2 + acc)
