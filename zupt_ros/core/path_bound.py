"""Path-aware analytic position bound: eqs. (11)/(12) of Wang et al. (2018) along the walked path.

Frames and units: navigation frame NED, horizontal (north, east) in m, times in s since the start
of navigation (alignment), ARW in rad/sqrt(s), headings in rad.

Derivation (the paper's eqs. 9-10, without the straight-walk assumption). The heading error is a
random walk psi(tau) = psi0 + int_0^tau ARW dW. A heading error increment d psi at time tau turns
the rest of the walk about the position p(tau) it happens at, so it moves the current position
p(t) by d psi J (p(t) - p(tau)), J the 90 deg rotation (north -> east). With independent
increments the horizontal heading covariance is

    P_h(t) = ARW^2 J M(t) J^T + psi0^2 J r r^T J^T,   r = p(t) - p(0),
    M(t) = int_0^t (p(t) - p(tau)) (p(t) - p(tau))^T dtau
         = t p p^T - p S1^T - S1 p^T + S2,  S1 = int p dtau,  S2 = int p p^T dtau.

S1, S2 are accumulated in closed form per stride, with the path between two footfalls (the
filter's positions at stance onset, `GaitEstimator`) taken as a straight segment walked at
constant speed (the paper's "t constant within a cycle"); the stride in progress runs from the
last footfall to the current position. Along the walking direction u and across it (q = J u):

    sigma_par^2  = k t + ARW^2 q^T M q + psi0^2 (q . r)^2
    sigma_perp^2 = k t + ARW^2 u^T M u + psi0^2 (u . r)^2

with k t the ZUPT-noise term of eq. (11) (isotropic in eqs. 11/12). On a straight walk at speed
v, M = v^2 t^3 / 3 u u^T, so this is eqs. (11)/(12) exactly (with the initial-heading extension of
`zupt_ros.core.analytic`); on a turning path the cross-track error of earlier strides becomes
along-track error.

Extension (not in the paper, 0 by default): a constant vertical gyro bias of sigma b (rad/s,
unobservable from ZUPTs, as the 15-state filter models it without ZARU) turns the heading by
b dtau at every instant, so it adds b^2 J m m^T J^T with m = int_0^t (p(t) - p(tau)) dtau =
t p - S1 (on a straight walk (b v t^2 / 2)^2 across). numpy only, no ROS.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["PathBound", "heading_moment_m2_s", "path_sigmas_m"]


def heading_moment_m2_s(t_s, north_m, east_m, seg_t_s, seg_n_m, seg_e_m, s1n, s1e, s2nn, s2ne,
                        s2ee, with_first=False):
    """M(t) (m^2 s, entries nn, ne, ee) at time ``t_s`` and position (north, east), from the
    accumulators after the last footfall (its time ``seg_t_s``, position ``seg_n/e_m``, and
    S1 (m s), S2 (m^2 s) up to it). Positions relative to the start of navigation. The stride in
    progress is the segment from the footfall to the current position. Plain arithmetic: floats
    or broadcasting arrays alike. ``with_first``: also return m = t p - S1 (m s, north and
    east) as a second item."""
    d = t_s - seg_t_s
    s1n = s1n + d * (seg_n_m + north_m) / 2.0
    s1e = s1e + d * (seg_e_m + east_m) / 2.0
    s2nn = s2nn + d * (seg_n_m * seg_n_m + seg_n_m * north_m + north_m * north_m) / 3.0
    s2ee = s2ee + d * (seg_e_m * seg_e_m + seg_e_m * east_m + east_m * east_m) / 3.0
    s2ne = s2ne + d * (seg_n_m * seg_e_m + (seg_n_m * east_m + north_m * seg_e_m) / 2.0
                       + north_m * east_m) / 3.0
    m_nn = t_s * north_m * north_m - 2.0 * north_m * s1n + s2nn
    m_ee = t_s * east_m * east_m - 2.0 * east_m * s1e + s2ee
    m_ne = t_s * north_m * east_m - north_m * s1e - east_m * s1n + s2ne
    if with_first:
        return (m_nn, m_ne, m_ee), (t_s * north_m - s1n, t_s * east_m - s1e)
    return m_nn, m_ne, m_ee


def path_sigmas_m(t_s, north_m, east_m, dir_n, dir_e, moment, zupt_rate_m2_per_s,
                  arw_rad_per_sqrt_s, initial_heading_sigma_rad=0.0, first_moment=None,
                  gyro_bias_sigma_rad_s=0.0):
    """(sigma_par, sigma_perp) in m along / across the unit walking direction (dir_n, dir_e),
    from M (`heading_moment_m2_s`), the eq. (11) rate k (m^2/s) and the position relative to the
    start (m); with ``gyro_bias_sigma_rad_s`` > 0 also the bias term from ``first_moment`` m
    (m s, north and east; `heading_moment_m2_s` with ``with_first=True``). Floats or arrays."""
    m_nn, m_ne, m_ee = moment
    a2 = arw_rad_per_sqrt_s * arw_rad_per_sqrt_s
    p2 = initial_heading_sigma_rad * initial_heading_sigma_rad
    kt = zupt_rate_m2_per_s * t_s
    # across: the displacement along u; along: the displacement along q = (-e, n)
    across = dir_n * dir_n * m_nn + 2.0 * dir_n * dir_e * m_ne + dir_e * dir_e * m_ee
    along = dir_e * dir_e * m_nn - 2.0 * dir_n * dir_e * m_ne + dir_n * dir_n * m_ee
    r_u = dir_n * north_m + dir_e * east_m
    r_q = -dir_e * north_m + dir_n * east_m
    var_par = kt + a2 * along + p2 * r_q * r_q
    var_perp = kt + a2 * across + p2 * r_u * r_u
    if gyro_bias_sigma_rad_s:
        b2 = gyro_bias_sigma_rad_s * gyro_bias_sigma_rad_s
        mn, me = first_moment
        m_u = dir_n * mn + dir_e * me
        m_q = -dir_e * mn + dir_n * me
        var_par = var_par + b2 * m_q * m_q
        var_perp = var_perp + b2 * m_u * m_u
    if isinstance(var_par, float):
        return math.sqrt(max(var_par, 0.0)), math.sqrt(max(var_perp, 0.0))
    return np.sqrt(np.maximum(var_par, 0.0)), np.sqrt(np.maximum(var_perp, 0.0))


class PathBound:
    """The accumulators S1, S2 over the footfalls of one navigation (see the module docstring).

    `start` at alignment (time and NED position), `add_footfall` at each stance onset, then
    `moment` / `sigmas` at any later time and position. `table` holds the accumulators after
    every footfall, so a batch of samples is evaluated vectorised (`moment_batch`).
    """

    def __init__(self):
        self.started = False
        self.footfalls = 0
        self._t0 = 0.0
        self._p0 = (0.0, 0.0)
        # per footfall c (0 = the start): time, position, S1 (n, e), S2 (nn, ne, ee); relative.
        # One float64 row (64 bytes) per footfall in a buffer grown by doubling, so `table` is a
        # view, not a copy of every row at each batch (per-batch cost independent of the walk's
        # length; a tuple per footfall was about 0.3 kB)
        self._buf = np.zeros((1, 8))
        self._n = 0

    def start(self, t_s: float, north_m: float, east_m: float) -> None:
        """Navigation starts at time ``t_s`` at (north, east): M = 0, no footfall yet."""
        self.started = True
        self.footfalls = 0
        self._t0 = float(t_s)
        self._p0 = (float(north_m), float(east_m))
        self._buf = np.zeros((64, 8))
        self._n = 1  # row 0: the start, all zero

    def _relative(self, t_s, north_m, east_m):
        return t_s - self._t0, north_m - self._p0[0], east_m - self._p0[1]

    def add_footfall(self, t_s: float, north_m: float, east_m: float) -> None:
        """Close the stride in progress at a footfall (stance onset) at time t_s, (north, east)."""
        if not self.started:
            return
        t, n, e = self._relative(float(t_s), float(north_m), float(east_m))
        T, an, ae, s1n, s1e, s2nn, s2ne, s2ee = self._buf[self._n - 1].tolist()
        d = t - T
        if self._n == self._buf.shape[0]:
            grown = np.zeros((2 * self._n, 8))
            grown[:self._n] = self._buf
            self._buf = grown  # views handed out by `table` keep the old rows
        self._buf[self._n] = (
            t, n, e, s1n + d * (an + n) / 2.0, s1e + d * (ae + e) / 2.0,
            s2nn + d * (an * an + an * n + n * n) / 3.0,
            s2ne + d * (an * ae + (an * e + n * ae) / 2.0 + n * e) / 3.0,
            s2ee + d * (ae * ae + ae * e + e * e) / 3.0)
        self._n += 1
        self.footfalls += 1

    def moment(self, t_s: float, north_m: float, east_m: float):
        """((M_nn, M_ne, M_ee) (m^2 s), (m_n, m_e) (m s)) and the relative (t, north, east)
        now."""
        t, n, e = self._relative(t_s, north_m, east_m)
        return (heading_moment_m2_s(t, n, e, *self._buf[self._n - 1].tolist(), with_first=True),
                (t, n, e))

    def sigmas(self, t_s, north_m, east_m, dir_n, dir_e, zupt_rate_m2_per_s,
               arw_rad_per_sqrt_s, initial_heading_sigma_rad=0.0, gyro_bias_sigma_rad_s=0.0):
        """(sigma_par, sigma_perp) in m now (NaN before `start`)."""
        if not self.started:
            return math.nan, math.nan
        (m, m1), (t, n, e) = self.moment(float(t_s), float(north_m), float(east_m))
        return path_sigmas_m(t, n, e, float(dir_n), float(dir_e), m, zupt_rate_m2_per_s,
                             arw_rad_per_sqrt_s, initial_heading_sigma_rad, m1,
                             gyro_bias_sigma_rad_s)

    def table(self) -> np.ndarray:
        """(footfalls + 1, 8): per footfall count c, (T, n, e, S1n, S1e, S2nn, S2ne, S2ee); a
        read-only view (O(1); rows added later do not change it)."""
        view = self._buf[:self._n]
        view.flags.writeable = False
        return view

    def moment_batch(self, t_s, north_m, east_m, footfall_count, table=None):
        """`moment` for arrays of samples, each with the footfall count it was taken at."""
        tab = self.table() if table is None else table
        # the 8 accumulators gathered column by column: contiguous (M,) arrays, so the
        # arithmetic below runs on unit strides (a row gather leaves them 64 bytes apart)
        cols = np.ascontiguousarray(tab.T).take(np.asarray(footfall_count, dtype=np.int64),
                                                axis=1)
        t, n, e = self._relative(np.asarray(t_s, float), np.asarray(north_m, float),
                                 np.asarray(east_m, float))
        return heading_moment_m2_s(t, n, e, *cols, with_first=True), (t, n, e)
