/* The compiled per-sample loop of `Navigator.run` (issue 13): strapdown step, covariance
 * propagation with the sparse Phi, ZUPT (and ZARU) in Joseph form, for the standard and the
 * right-invariant error models of `zupt_ros.core.kalman`, 9 or 15 states.
 *
 * The arithmetic mirrors `zupt_ros.core.ekf.ZuptEkf` (`propagate`, `zero_velocity_update`,
 * `zero_angular_rate_update`, `_apply` with the exact left Jacobian, `_grow_kick_cov`) and
 * `kalman.velocity_update` operation by operation, so that both give the same numbers to
 * rounding (test/test_kernel.py). A ZUPT whose NIS exceeds the innovation gate is rare and
 * needs an eigen-decomposition (`ekf._unexplained_variance`): the kernel stops before that
 * sample, restoring the state, and Python navigates it. Frames and units as
 * there: navigation frame NED, SI, quaternion (w, x, y, z) of C_bn, covariance in the standard
 * NED error coordinates (attitude, velocity, position[, gyro bias, accelerometer bias]).
 *
 * Plain C99 and the CPython C API with the buffer protocol: no numpy headers. The state vector
 * layout (S_*) and the parameter layout (P_*) are shared with `zupt_ros.core.kernel`.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <math.h>
#include <stdint.h>
#include <string.h>

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

#define NMAX 15
#define MAX_STRIDE_S 2.0 /* ekf.MAX_STRIDE_S */

/* state vector (float64), see kernel.py */
enum {
    S_Q = 0, S_V = 4, S_P = 7, S_BG = 10, S_BA = 13, S_WPREV = 16, S_FBPREV = 19,
    S_FNPREV = 22, S_ZUPTS = 25, S_ZUPTED = 26, S_STRIDE = 27, S_STRIDE_OK = 28,
    S_LASTDT = 29, S_QTURN = 30, S_QTURN_OK = 34, S_TLAST = 35, S_STEPS = 36, S_STANCE = 37,
    S_LASTSF = 38, S_GRAVITY = 41, S_SINCEZ = 42, S_KICKS = 43, S_KICKCOV = 49, S_TILT = 52,
    S_TREJ = 59, S_TURNS = 60, S_HEADM = 63, S_CLIPH = 66, S_ROLL = 67, S_ROLLU = 70,
    S_HBDROP = 72, S_LEN = 73
};
/* parameters (float64) */
enum {
    P_N = 0, P_INVARIANT = 1, P_ZUPT_VAR = 2, P_ZUPT_CORR = 3, P_SCALE_VAR = 4,
    P_STANCE_VEL_VAR = 5, P_ZARU = 6, P_ZARU_VAR = 7, P_MAX_GAP = 8, P_QRATE = 9,
    P_GATE = 24, P_TILT_COS = 25, P_TILT_MAX_S = 26, P_ROLL_VAR = 27, P_LEN = 28
};

typedef struct {
    int n;
    int invariant;
    double zupt_var, zupt_corr, scale_var, stance_vel_var, zaru_var, max_gap, gate, roll_var;
    double tilt_cos, tilt_max_s; /* Navigator._step's tilt test */
    int zaru;
    double q_rate[NMAX];
} params_t;

typedef struct { int i, j; double v; } entry_t;

/* ---------------------------------------------------------------- small rotations ------ */

/* q * exp(r) (left = 0) or exp(r) * q (left = 1), normalised with w >= 0 (ekf._rotated_quaternion) */
static void rotated_quaternion(double *q, double rx, double ry, double rz, int left)
{
    double angle_sq = rx * rx + ry * ry + rz * rz;
    double s, ew;
    if (angle_sq < 1e-12) {
        s = 0.5 - angle_sq / 48.0;
        ew = 1.0 - angle_sq / 8.0;
    } else {
        double angle = sqrt(angle_sq);
        s = sin(0.5 * angle) / angle;
        ew = cos(0.5 * angle);
    }
    double e[4] = {ew, rx * s, ry * s, rz * s};
    const double *a = left ? e : q;
    const double *b = left ? q : e;
    double aw = a[0], ax = a[1], ay = a[2], az = a[3];
    double bw = b[0], bx = b[1], by = b[2], bz = b[3];
    double w = aw * bw - ax * bx - ay * by - az * bz;
    double x = aw * bx + ax * bw + ay * bz - az * by;
    double y = aw * by - ax * bz + ay * bw + az * bx;
    double z = aw * bz + ax * by - ay * bx + az * bw;
    double nrm = 1.0 / sqrt(w * w + x * x + y * y + z * z);
    if (w < 0)
        nrm = -nrm;
    q[0] = w * nrm;
    q[1] = x * nrm;
    q[2] = y * nrm;
    q[3] = z * nrm;
}

/* C(q) v (ekf._rotate) */
static void rotate(const double *q, double vx, double vy, double vz, double *out)
{
    double w = q[0], x = q[1], y = q[2], z = q[3];
    double tx = 2.0 * (y * vz - z * vy);
    double ty = 2.0 * (z * vx - x * vz);
    double tz = 2.0 * (x * vy - y * vx);
    out[0] = vx + w * tx + (y * tz - z * ty);
    out[1] = vy + w * ty + (z * tx - x * tz);
    out[2] = vz + w * tz + (x * ty - y * tx);
}

/* Exp(r) u (ekf._small_rotation), in place */
static void small_rotation(double rx, double ry, double rz, double *u)
{
    if (rx * rx + ry * ry + rz * rz > 1e-4) {
        double q[4] = {1.0, 0.0, 0.0, 0.0};
        rotated_quaternion(q, rx, ry, rz, 1);
        rotate(q, u[0], u[1], u[2], u);
        return;
    }
    double ux = u[0], uy = u[1], uz = u[2];
    double cx = ry * uz - rz * uy, cy = rz * ux - rx * uz, cz = rx * uy - ry * ux;
    u[0] = ux + cx + 0.5 * (ry * cz - rz * cy);
    u[1] = uy + cy + 0.5 * (rz * cx - rx * cz);
    u[2] = uz + cz + 0.5 * (rx * cy - ry * cx);
}

/* J(r) u, the exact left Jacobian of SO(3) (ekf._left_jacobian_apply), in place */
static void left_jacobian_apply(double rx, double ry, double rz, double *u)
{
    double a2 = rx * rx + ry * ry + rz * rz;
    double c1, c2;
    if (a2 < 1e-6) {
        c1 = 0.5 - a2 / 24.0;
        c2 = 1.0 / 6.0 - a2 / 120.0;
    } else {
        double a = sqrt(a2);
        c1 = (1.0 - cos(a)) / a2;
        c2 = (a - sin(a)) / (a2 * a);
    }
    double ux = u[0], uy = u[1], uz = u[2];
    double cx = ry * uz - rz * uy, cy = rz * ux - rx * uz, cz = rx * uy - ry * ux;
    u[0] = ux + c1 * cx + c2 * (ry * cz - rz * cy);
    u[1] = uy + c1 * cy + c2 * (rz * cx - rx * cz);
    u[2] = uz + c1 * cz + c2 * (rx * cy - ry * cx);
}

/* -------------------------------------------------------------- matrix helpers ---------- */

/* Covariance sandwiches P <- (I + E) P (I + E)^T for the two sparse E of the filter, in place:
 * A = P + E P column by column, then P = A + A E^T row by row, each new entry summed as
 * x_i + v_1 x_j1 + v_2 x_j2 + .. over the entries of E in row i, left to right (fixed order,
 * so the numbers do not depend on how the loops are arranged). Only rows / columns 0..8 change;
 * the rest of the matrix is neither read twice nor copied. */

/* The propagation's Phi = I + E (kalman.transition_matrix / write_transition_15) applied to
 * the n values x[0], x[s], .. x[(n-1) s] (a column of P, s = n, or a row, s = 1): the changed
 * entries 0..8 into y. Row i of E: [f dt x] then (15 states) the bias block m = -C(q) dt in
 * the velocity rows; m in the attitude rows; dt in the position rows. */
static inline void phi_apply(const double *x, const int s, const int bias, const double *m,
                             const double *f, double dt, double *y)
{
    double x0 = x[0], x1 = x[s], x2 = x[2 * s];
    if (bias) {
        double x9 = x[9 * s], x10 = x[10 * s], x11 = x[11 * s];
        double x12 = x[12 * s], x13 = x[13 * s], x14 = x[14 * s];
        y[0] = x0 + m[0] * x9 + m[1] * x10 + m[2] * x11;
        y[1] = x1 + m[3] * x9 + m[4] * x10 + m[5] * x11;
        y[2] = x2 + m[6] * x9 + m[7] * x10 + m[8] * x11;
        y[3] = x[3 * s] + f[0] * x1 + f[1] * x2 + m[0] * x12 + m[1] * x13 + m[2] * x14;
        y[4] = x[4 * s] + f[2] * x0 + f[3] * x2 + m[3] * x12 + m[4] * x13 + m[5] * x14;
        y[5] = x[5 * s] + f[4] * x0 + f[5] * x1 + m[6] * x12 + m[7] * x13 + m[8] * x14;
    } else {
        y[0] = x0;
        y[1] = x1;
        y[2] = x2;
        y[3] = x[3 * s] + f[0] * x1 + f[1] * x2;
        y[4] = x[4 * s] + f[2] * x0 + f[3] * x2;
        y[5] = x[5 * s] + f[4] * x0 + f[5] * x1;
    }
    y[6] = x[6 * s] + dt * x[3 * s];
    y[7] = x[7 * s] + dt * x[4 * s];
    y[8] = x[8 * s] + dt * x[5 * s];
}

/* P <- Phi P Phi^T (n = 9: no bias blocks; 15: with them). f: the entries (3, 1), (3, 2),
 * (4, 0), (4, 2), (5, 0), (5, 1) of E, m: the 3 x 3 bias block (row-major). */
static inline void phi_sandwich_n(double *p, const int n, const double *m, const double *f,
                                  double dt)
{
    const int bias = n == 15;
    const int first = bias ? 0 : 3; /* rows/columns 0..2 change only with the bias blocks */
    for (int c = 0; c < n; c++) {
        double y[9];
        phi_apply(p + c, n, bias, m, f, dt, y);
        for (int i = first; i < 9; i++)
            p[i * n + c] = y[i];
    }
    for (int r = 0; r < n; r++) {
        double y[9], *pr = p + r * n;
        phi_apply(pr, 1, bias, m, f, dt, y);
        for (int i = first; i < 9; i++)
            pr[i] = y[i];
    }
}

/* J^-1 (sign = +1) or J (sign = -1) of kalman's module docstring at (v, p): [v x], [p x]
 * (times sign) in the attitude columns of the velocity and position rows */
static int readout_entries(const double *v, const double *p, double sign, entry_t *e)
{
    int k = 0;
    for (int blk = 0; blk < 2; blk++) {
        const double *x = blk ? p : v;
        int r0 = blk ? 6 : 3;
        e[k++] = (entry_t){r0 + 0, 1, -sign * x[2]};
        e[k++] = (entry_t){r0 + 0, 2, sign * x[1]};
        e[k++] = (entry_t){r0 + 1, 0, sign * x[2]};
        e[k++] = (entry_t){r0 + 1, 2, -sign * x[0]};
        e[k++] = (entry_t){r0 + 2, 0, -sign * x[1]};
        e[k++] = (entry_t){r0 + 2, 1, sign * x[0]};
    }
    return k;
}

/* Solve S X = B (3x3 S, B 3 x m, in place in B) by LU with partial pivoting. */
static void solve3(const double *s_in, double *b, int m)
{
    double s[9];
    memcpy(s, s_in, sizeof s);
    for (int c = 0; c < 3; c++) {
        int piv = c;
        for (int r = c + 1; r < 3; r++)
            if (fabs(s[r * 3 + c]) > fabs(s[piv * 3 + c]))
                piv = r;
        if (piv != c) {
            for (int k = 0; k < 3; k++) {
                double tmp = s[c * 3 + k];
                s[c * 3 + k] = s[piv * 3 + k];
                s[piv * 3 + k] = tmp;
            }
            for (int k = 0; k < m; k++) {
                double tmp = b[c * m + k];
                b[c * m + k] = b[piv * m + k];
                b[piv * m + k] = tmp;
            }
        }
        for (int r = c + 1; r < 3; r++) {
            double f = s[r * 3 + c] / s[c * 3 + c];
            for (int k = c; k < 3; k++)
                s[r * 3 + k] -= f * s[c * 3 + k];
            for (int k = 0; k < m; k++)
                b[r * m + k] -= f * b[c * m + k];
        }
    }
    for (int c = 2; c >= 0; c--) {
        for (int k = 0; k < m; k++) {
            double acc = b[c * m + k];
            for (int r = c + 1; r < 3; r++)
                acc -= s[c * 3 + r] * b[r * m + k];
            b[c * m + k] = acc / s[c * 3 + c];
        }
    }
}

/* kalman.joseph_update for H selecting states off..off+2, R = var I: P in place, dx out;
 * returns the NIS y^T S^-1 y */
static double joseph_select(double *p, int n, int off, double var, const double *y, double *dx)
{
    double s[9], kt[3 * NMAX]; /* kt = K^T (3 x n) */
    for (int a = 0; a < 3; a++)
        for (int b = 0; b < 3; b++)
            s[a * 3 + b] = p[(off + a) * n + off + b] + (a == b ? var : 0.0);
    double sy[3] = {y[0], y[1], y[2]};
    solve3(s, sy, 1);
    double nis = y[0] * sy[0] + y[1] * sy[1] + y[2] * sy[2];
    for (int a = 0; a < 3; a++)
        for (int j = 0; j < n; j++)
            kt[a * n + j] = p[j * n + off + a]; /* (P H^T)^T */
    solve3(s, kt, n);
    for (int j = 0; j < n; j++)
        dx[j] = kt[0 * n + j] * y[0] + kt[1 * n + j] * y[1] + kt[2 * n + j] * y[2];
    /* B = (I - K H) P = P - K P[off rows]; P' = B (I - K H)^T + var K K^T */
    double b[NMAX * NMAX];
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++)
            b[i * n + j] = p[i * n + j] - (kt[i] * p[off * n + j] + kt[n + i] * p[(off + 1) * n + j]
                                           + kt[2 * n + i] * p[(off + 2) * n + j]);
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++)
            p[i * n + j] = b[i * n + j] - (b[i * n + off] * kt[j] + b[i * n + off + 1] * kt[n + j]
                                           + b[i * n + off + 2] * kt[2 * n + j])
                           + var * (kt[i] * kt[j] + kt[n + i] * kt[n + j]
                                    + kt[2 * n + i] * kt[2 * n + j]);
    for (int i = 0; i < n; i++)
        for (int j = i + 1; j < n; j++) {
            double m = 0.5 * (p[i * n + j] + p[j * n + i]);
            p[i * n + j] = p[j * n + i] = m;
        }
    return nis;
}

/* kalman.velocity_update: H = [0 I 0 ...], R = var I, innovation y. P in place, dx out;
 * returns the NIS. */
static double velocity_update(double *p, int n, const double *y, double var, double *dx)
{
    for (int i = 0; i < n; i++)
        for (int j = i; j < n; j++) {
            double m = (p[i * n + j] + p[j * n + i]) * 0.5;
            p[i * n + j] = p[j * n + i] = m;
        }
    const double *hp0 = p + 3 * n, *hp1 = p + 4 * n, *hp2 = p + 5 * n;
    double a = hp0[3], b = hp0[4], c = hp0[5], e = hp1[4], f = hp1[5], i = hp2[5];
    a += var;
    e += var;
    i += var;
    double co_a = e * i - f * f, co_b = f * c - b * i, co_c = b * f - e * c;
    double inv_det = 1.0 / (a * co_a + b * co_b + c * co_c);
    double s00 = co_a * inv_det, s01 = co_b * inv_det, s02 = co_c * inv_det;
    double s11 = (a * i - c * c) * inv_det, s12 = (c * b - a * f) * inv_det;
    double s22 = (a * e - b * b) * inv_det;
    double t00 = a * s00 + b * s01 + c * s02, t01 = a * s01 + b * s11 + c * s12;
    double t02 = a * s02 + b * s12 + c * s22;
    double t10 = b * s00 + e * s01 + f * s02, t11 = b * s01 + e * s11 + f * s12;
    double t12 = b * s02 + e * s12 + f * s22;
    double t20 = c * s00 + f * s01 + i * s02, t21 = c * s01 + f * s11 + i * s12;
    double t22 = c * s02 + f * s12 + i * s22;
    double w00 = 2.0 * s00 - (s00 * t00 + s01 * t10 + s02 * t20);
    double w01 = 2.0 * s01 - (s00 * t01 + s01 * t11 + s02 * t21);
    double w02 = 2.0 * s02 - (s00 * t02 + s01 * t12 + s02 * t22);
    double w11 = 2.0 * s11 - (s01 * t01 + s11 * t11 + s12 * t21);
    double w12 = 2.0 * s12 - (s01 * t02 + s11 * t12 + s12 * t22);
    double w22 = 2.0 * s22 - (s02 * t02 + s12 * t12 + s22 * t22);
    double l00, l10, l20, l11, l21, l22, d11, d22;
    if (!(w00 > 0.0))
        goto general;
    l00 = sqrt(w00);
    l10 = w01 / l00;
    l20 = w02 / l00;
    d11 = w11 - l10 * l10;
    if (!(d11 > 0.0))
        goto general;
    l11 = sqrt(d11);
    l21 = (w12 - l20 * l10) / l11;
    d22 = w22 - l20 * l20 - l21 * l21;
    if (!(d22 > 0.0))
        goto general;
    l22 = sqrt(d22);
    {
        double y0 = y[0], y1 = y[1], y2 = y[2];
        double u0 = s00 * y0 + s01 * y1 + s02 * y2;
        double u1 = s01 * y0 + s11 * y1 + s12 * y2;
        double u2 = s02 * y0 + s12 * y1 + s22 * y2;
        double g0[NMAX], g1[NMAX], g2[NMAX];
        for (int j = 0; j < n; j++) {
            g0[j] = l00 * hp0[j] + l10 * hp1[j] + l20 * hp2[j];
            g1[j] = l11 * hp1[j] + l21 * hp2[j];
            g2[j] = l22 * hp2[j];
            dx[j] = u0 * hp0[j] + u1 * hp1[j] + u2 * hp2[j];
        }
        for (int r = 0; r < n; r++)
            for (int col = r; col < n; col++) {
                double m = p[r * n + col] - (g0[r] * g0[col] + g1[r] * g1[col] + g2[r] * g2[col]);
                p[r * n + col] = p[col * n + r] = m;
            }
        return y0 * u0 + y1 * u1 + y2 * u2;
    }
general:
    return joseph_select(p, n, 3, var, y, dx);
}

/* ----------------------------------------------------------------- the filter ----------- */

typedef struct {
    double *s;   /* state vector */
    double *cov; /* n x n */
    const params_t *pr;
} filt_t;

/* ZuptEkf._apply */
static void apply_dx(filt_t *F, const double *dx)
{
    double *s = F->s;
    double rx = dx[0], ry = dx[1], rz = dx[2];
    rotated_quaternion(s + S_Q, rx, ry, rz, 1);
    double *v = s + S_V, *p = s + S_P;
    if (F->pr->invariant) {
        small_rotation(rx, ry, rz, v);
        small_rotation(rx, ry, rz, p);
        double jv[3] = {dx[3], dx[4], dx[5]}, jp[3] = {dx[6], dx[7], dx[8]};
        left_jacobian_apply(rx, ry, rz, jv);
        left_jacobian_apply(rx, ry, rz, jp);
        v[0] = v[0] + jv[0];
        v[1] = v[1] + jv[1];
        v[2] = v[2] + jv[2];
        p[0] = p[0] + jp[0];
        p[1] = p[1] + jp[1];
        p[2] = p[2] + jp[2];
    } else {
        v[0] = v[0] + dx[3];
        v[1] = v[1] + dx[4];
        v[2] = v[2] + dx[5];
        p[0] = p[0] + dx[6];
        p[1] = p[1] + dx[7];
        p[2] = p[2] + dx[8];
    }
    if (F->pr->n == 15) {
        for (int k = 0; k < 3; k++) {
            s[S_BG + k] = s[S_BG + k] + dx[9 + k];
            s[S_BA + k] = s[S_BA + k] + dx[12 + k];
            s[S_WPREV + k] = s[S_WPREV + k] - dx[9 + k];
            s[S_FBPREV + k] = s[S_FBPREV + k] - dx[12 + k];
        }
    }
    rotate(s + S_Q, s[S_FBPREV], s[S_FBPREV + 1], s[S_FBPREV + 2], s + S_FNPREV);
}

/* ZuptEkf.propagate (no clipped axes) */
static void propagate(filt_t *F, double dt, const double *gyro, const double *accel)
{
    double *s = F->s, *cov = F->cov;
    const params_t *pr = F->pr;
    int n = pr->n;
    double wx = gyro[0] - s[S_BG], wy = gyro[1] - s[S_BG + 1], wz = gyro[2] - s[S_BG + 2];
    double fbx = accel[0] - s[S_BA], fby = accel[1] - s[S_BA + 1], fbz = accel[2] - s[S_BA + 2];
    double h = 0.5 * dt;
    double pwx = s[S_WPREV], pwy = s[S_WPREV + 1], pwz = s[S_WPREV + 2];
    double c = dt * dt / 12.0;
    double rx = (pwx + wx) * h + c * (pwy * wz - pwz * wy);
    double ry = (pwy + wy) * h + c * (pwz * wx - pwx * wz);
    double rz = (pwz + wz) * h + c * (pwx * wy - pwy * wx);
    double *q = s + S_Q;
    rotated_quaternion(q, rx, ry, rz, 0);
    double fn[3];
    rotate(q, fbx, fby, fbz, fn);
    const double *pf = s + S_FNPREV;
    double fmx = (pf[0] + fn[0]) * 0.5, fmy = (pf[1] + fn[1]) * 0.5, fmz = (pf[2] + fn[2]) * 0.5;
    double *v = s + S_V, *p = s + S_P;
    double vx = v[0] + fmx * dt, vy = v[1] + fmy * dt, vz = v[2] + (fmz + s[S_GRAVITY]) * dt;
    p[0] = p[0] + (v[0] + vx) * h;
    p[1] = p[1] + (v[1] + vy) * h;
    p[2] = p[2] + (v[2] + vz) * h;
    v[0] = vx;
    v[1] = vy;
    v[2] = vz;
    s[S_LASTSF] = fmx;
    s[S_LASTSF + 1] = fmy;
    s[S_LASTSF + 2] = fmz;
    s[S_LASTDT] = dt;
    if (s[S_ZUPTED] == 0.0)
        s[S_ZUPTS] = 0.0;
    if (s[S_STRIDE_OK] != 0.0)
        s[S_STRIDE] += dt;
    s[S_SINCEZ] += dt;
    s[S_ZUPTED] = 0.0;
    /* Phi = I + E (kalman.transition_matrix / write_transition_15): [f dt x] in the velocity
     * rows' attitude columns, dt in the position rows' velocity columns and (15 states)
     * -C(q) dt (ekf._dcm_entries(q, -dt)) in the attitude rows' gyro-bias and the velocity
     * rows' accelerometer-bias columns */
    double fx_dt = fmx * dt, fy_dt = fmy * dt, fz_dt = fmz * dt;
    const double f[6] = {fz_dt, -fy_dt, -fz_dt, fx_dt, fy_dt, -fx_dt};
    if (n == 15) {
        double w = q[0], x = q[1], y = q[2], z = q[3];
        double xx = x * x, yy = y * y, zz = z * z, xy = x * y, xz = x * z, yz = y * z;
        double ww_x = w * x, ww_y = w * y, ww_z = w * z;
        double sc = -dt, t2 = 2.0 * sc;
        const double m[9] = {sc - t2 * (yy + zz), t2 * (xy - ww_z), t2 * (xz + ww_y),
                             t2 * (xy + ww_z), sc - t2 * (xx + zz), t2 * (yz - ww_x),
                             t2 * (xz - ww_y), t2 * (yz + ww_x), sc - t2 * (xx + yy)};
        phi_sandwich_n(cov, 15, m, f, dt);
    } else {
        phi_sandwich_n(cov, 9, NULL, f, dt);
    }
    for (int k = 0; k < n; k++)
        cov[k * n + k] += pr->q_rate[k] * dt;
    s[S_WPREV] = wx;
    s[S_WPREV + 1] = wy;
    s[S_WPREV + 2] = wz;
    s[S_FBPREV] = fbx;
    s[S_FBPREV + 1] = fby;
    s[S_FBPREV + 2] = fbz;
    s[S_FNPREV] = fn[0];
    s[S_FNPREV + 1] = fn[1];
    s[S_FNPREV + 2] = fn[2];
}

/* `readout_entries`' I + E applied to x[0], x[s], .. (a column of P, s = n, or a row, s = 1):
 * the changed entries 3..8 into y[3..8], each sum over its row's two entries in their order */
static inline void readout_apply(const double *x, const int s, const double *e, double *y)
{
    double x0 = x[0], x1 = x[s], x2 = x[2 * s];
    y[3] = x[3 * s] + e[0] * x1 + e[1] * x2;
    y[4] = x[4 * s] + e[2] * x0 + e[3] * x2;
    y[5] = x[5 * s] + e[4] * x0 + e[5] * x1;
    y[6] = x[6 * s] + e[6] * x1 + e[7] * x2;
    y[7] = x[7 * s] + e[8] * x0 + e[9] * x2;
    y[8] = x[8 * s] + e[10] * x0 + e[11] * x1;
}

static inline void readout_sandwich_n(double *p, const int n, const double *e)
{
    for (int c = 0; c < n; c++) {
        double y[9];
        readout_apply(p + c, n, e, y);
        for (int i = 3; i < 9; i++)
            p[i * n + c] = y[i];
    }
    for (int r = 0; r < n; r++) {
        double y[9], *pr = p + r * n;
        readout_apply(pr, 1, e, y);
        for (int i = 3; i < 9; i++)
            pr[i] = y[i];
    }
}

/* P <- (I + E) P (I + E)^T with E = `readout_entries` (to / from the invariant error) */
static void to_invariant(filt_t *F, double sign)
{
    entry_t e[12];
    readout_entries(F->s + S_V, F->s + S_P, sign, e);
    double v[12];
    for (int k = 0; k < 12; k++)
        v[k] = e[k].v;
    if (F->pr->n == 15)
        readout_sandwich_n(F->cov, 15, v);
    else
        readout_sandwich_n(F->cov, 9, v);
}

/* ZuptEkf._grow_kick_cov: the heading kicks' (and the scale error's) consider term brought to
 * the current position */

/* A consider term of the horizontal position block brought to its new value nw (nn, ne, ee):
 * the change since the last value old is added to cov (n x n), and old becomes nw. */
static void add_horizontal_change(double *cov, int n, double *old, const double nw[3])
{
    double d0 = nw[0] - old[0], d1 = nw[1] - old[1], d2 = nw[2] - old[2];
    old[0] = nw[0];
    old[1] = nw[1];
    old[2] = nw[2];
    cov[6 * n + 6] += d0;
    cov[6 * n + 7] += d1;
    cov[7 * n + 6] += d1;
    cov[7 * n + 7] += d2;
}

static void grow_kick_cov(filt_t *F)
{
    double *s = F->s, *cov = F->cov;
    int n = F->pr->n;
    const double *k = s + S_KICKS;
    double s0 = k[0], s1n = k[1], s1e = k[2], s2nn = k[3], s2ne = k[4], s2ee = k[5];
    double pn = s[S_P], pe = s[S_P + 1];
    double m_nn = s0 * pn * pn - 2.0 * pn * s1n + s2nn;
    double m_ee = s0 * pe * pe - 2.0 * pe * s1e + s2ee;
    double m_ne = s0 * pn * pe - pn * s1e - pe * s1n + s2ne;
    /* the scale error's rank-one term s^2 u u^T, u = e_z x (D p - sum_k dpsi_k p_k) */
    const double *d = s + S_TURNS;
    double s2 = F->pr->scale_var;
    double wn = d[0] * pn - d[1], we = d[0] * pe - d[2];
    /* the rolling foot's rank-one term h^2 u u^T, u = sum_k w_k T_k */
    double h2 = F->pr->roll_var, un = s[S_ROLLU], ue = s[S_ROLLU + 1];
    double nw[3] = {m_ee + s2 * we * we + h2 * un * un, -m_ne - s2 * wn * we + h2 * un * ue,
                    m_nn + s2 * wn * wn + h2 * ue * ue};
    double *old = s + S_KICKCOV;
    add_horizontal_change(cov, n, old, nw);
}

/* ekf.heading_position_moment: E[e e^T] (nn, ne, ee) of e = (R(psi) - I) p + J(psi) x, psi ~
 * N(0, v), x | psi ~ N(c psi / v, S), by the trapezoid rule on psi / sqrt(v) in [-9, 9] */
static void heading_position_moment(double v, double c_n, double c_e, double s_nn, double s_ne,
                                    double s_ee, double p_n, double p_e, double *out)
{
    double sig = sqrt(v);
    double step = 2.0 * M_PI / (sig + 9.0);
    int half = (int)ceil(9.0 / step);
    double wsum = 0.0, e_nn = 0.0, e_ne = 0.0, e_ee = 0.0;
    for (int j = -half; j <= half; j++) {
        double x = j * step;
        double w = exp(-0.5 * x * x);
        double psi = x * sig;
        double co = cos(psi), si = sin(psi), alpha, beta;
        if (fabs(psi) < 1e-4) {
            alpha = 1.0 - psi * psi / 6.0;
            beta = 0.5 * psi;
        } else {
            alpha = si / psi;
            beta = (1.0 - co) / psi;
        }
        double kx = sig > 0.0 ? x / sig : 0.0;
        double cn = c_n * kx, ce = c_e * kx;
        double m_n = (co - 1.0) * p_n - si * p_e + alpha * cn - beta * ce;
        double m_e = si * p_n + (co - 1.0) * p_e + beta * cn + alpha * ce;
        double a2 = alpha * alpha, ab = alpha * beta, b2 = beta * beta;
        double j_nn = a2 * s_nn - 2.0 * ab * s_ne + b2 * s_ee;
        double j_ne = a2 * s_ne + ab * (s_nn - s_ee) - b2 * s_ne;
        double j_ee = a2 * s_ee + 2.0 * ab * s_ne + b2 * s_nn;
        wsum += w;
        e_nn += w * (m_n * m_n + j_nn);
        e_ne += w * (m_n * m_e + j_ne);
        e_ee += w * (m_e * m_e + j_ee);
    }
    out[0] = e_nn / wsum;
    out[1] = e_ne / wsum;
    out[2] = e_ee / wsum;
}

/* ekf._psd_part: [A]_+ of A = [[a, b], [b, d]] */
static void psd_part(double a, double b, double d, double *out)
{
    double mean = 0.5 * (a + d), rad = hypot(0.5 * (a - d), b);
    double hi = mean + rad, lo = mean - rad;
    if (lo >= 0.0) {
        out[0] = a, out[1] = b, out[2] = d;
    } else if (hi <= 0.0) {
        out[0] = out[1] = out[2] = 0.0;
    } else {
        double f = hi / (hi - lo);
        out[0] = f * (a - lo), out[1] = f * b, out[2] = f * (d - lo);
    }
}

/* ZuptEkf._grow_heading_moment: the heading's exact-rotation consider term of the horizontal
 * position covariance, at the first ZUPT of a stance (invariant) */
static void grow_heading_moment(filt_t *F)
{
    double *s = F->s, *cov = F->cov;
    int n = F->pr->n;
    double *old = s + S_HEADM;
    double var = cov[2 * n + 2];
    if (!(var > 0.0))
        return;
    double p_n = s[S_P], p_e = s[S_P + 1], p_d = s[S_P + 2];
    /* rows of (psi, x_n, x_e): x = dp + [p x] phi */
    int idx[3][3] = {{2, 2, 2}, {6, 2, 1}, {7, 0, 2}};
    double val[3][3] = {{1.0, 0.0, 0.0}, {1.0, p_e, -p_d}, {1.0, p_d, -p_n}};
    double m[3][3];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) {
            double acc = 0.0;
            for (int a = 0; a < 3; a++)
                for (int b = 0; b < 3; b++)
                    acc += val[i][a] * cov[idx[i][a] * n + idx[j][b]] * val[j][b];
            m[i][j] = acc;
        }
    double f_nn = cov[6 * n + 6] - old[0], f_ne = cov[6 * n + 7] - old[1];
    double f_ee = cov[7 * n + 7] - old[2];
    double x_nn = m[1][1] - old[0], x_ne = m[1][2] - old[1], x_ee = m[2][2] - old[2];
    double c_n = m[1][0], c_e = m[2][0];
    double e[3], nw[3];
    heading_position_moment(var, c_n, c_e, x_nn - c_n * c_n / var, x_ne - c_n * c_e / var,
                            x_ee - c_e * c_e / var, p_n, p_e, e);
    psd_part(e[0] - f_nn, e[1] - f_ne, e[2] - f_ee, nw);
    add_horizontal_change(cov, n, old, nw);
}

/* ZuptEkf.zero_velocity_update with the measurement z (NULL or all zero: a ZUPT; else the
 * standard formulation only: the caller hands an invariant one to Python). Returns 1, the
 * state and covariance left half updated, when the NIS exceeds the innovation gate (the caller
 * restores them and hands the sample to Python, which books the unexplained part:
 * ZuptEkf._book_unexplained); else 0. */
static int zupt(filt_t *F, const double *z)
{
    double *s = F->s, *cov = F->cov;
    const params_t *pr = F->pr;
    int n = pr->n;
    double k = s[S_ZUPTS] = s[S_ZUPTS] + 1.0;
    s[S_ZUPTED] = 1.0;
    double dt = s[S_LASTDT];
    double ratio = dt > 0.0 ? pr->zupt_corr / dt : 0.0;
    double every = nearbyint(ratio); /* Python's round: half to even */
    if (every < 1.0)
        every = 1.0;
    double frac = ratio / every;
    double var = pr->zupt_var * (frac > 1.0 ? frac : 1.0);
    if (every > 1.0 && fmod(k - 1.0, every) != 0.0)
        return 0;
    if (k == 1.0) {
        if (s[S_STRIDE_OK] != 0.0 && s[S_HBDROP] > 0.0) /* ZuptEkf._heading_bias_dropped */
            cov[2 * n + 2] += 2.0 * s[S_HBDROP] * s[S_STRIDE];
        if (s[S_STRIDE_OK] != 0.0 && pr->stance_vel_var > 0.0) {
            double stride = s[S_STRIDE] < MAX_STRIDE_S ? s[S_STRIDE] : MAX_STRIDE_S;
            double add = pr->stance_vel_var * stride * stride;
            for (int a = 6; a < 9; a++)
                cov[a * n + a] += add;
        }
        double *roll = s + S_ROLL;
        if (s[S_STRIDE_OK] != 0.0 && roll[2] > 0.0) {
            double span = (s[S_STRIDE] < MAX_STRIDE_S ? s[S_STRIDE] : MAX_STRIDE_S) / roll[2];
            s[S_ROLLU] += roll[0] * span;
            s[S_ROLLU + 1] += roll[1] * span;
        }
        roll[0] = roll[1] = roll[2] = 0.0;
        s[S_STRIDE] = 0.0;
        s[S_STRIDE_OK] = 1.0;
        s[S_CLIPH] = 0.0; /* the stride's clip heading variance: booked only if gated (Python) */
    }
    if (pr->roll_var > 0.0) {
        const double *w = s + S_WPREV, *fb = s + S_FBPREV;
        double f = sqrt(fb[0] * fb[0] + fb[1] * fb[1] + fb[2] * fb[2]);
        if (f > 0.0) { /* omega x up_b (1/s), up_b the body's specific force direction */
            double r[3];
            rotate(s + S_Q, (w[1] * fb[2] - w[2] * fb[1]) / f, (w[2] * fb[0] - w[0] * fb[2]) / f,
                   (w[0] * fb[1] - w[1] * fb[0]) / f, r);
            s[S_ROLL] += r[0];
            s[S_ROLL + 1] += r[1];
            s[S_ROLL + 2] += 1.0;
        }
    }
    if (k == 1.0 && pr->scale_var > 0.0) {
        const double *q = s + S_Q;
        double *q0 = s + S_QTURN;
        if (s[S_QTURN_OK] != 0.0) {
            /* ekf._turn_about_vertical: the twist about the NED vertical of q * conj(q0) */
            double dw = q[0] * q0[0] + q[1] * q0[1] + q[2] * q0[2] + q[3] * q0[3];
            double dz = q0[0] * q[3] - q[0] * q0[3] - q[1] * q0[2] + q[2] * q0[1];
            double turn = remainder(2.0 * atan2(dz, dw), 2.0 * M_PI);
            cov[2 * n + 2] += pr->scale_var * turn * turn;
            s[S_TURNS] += turn;
            s[S_TURNS + 1] += turn * s[S_P];
            s[S_TURNS + 2] += turn * s[S_P + 1];
        }
        q0[0] = q[0];
        q0[1] = q[1];
        q0[2] = q[2];
        q0[3] = q[3];
        s[S_QTURN_OK] = 1.0;
    }
    double innov[3] = {-s[S_V], -s[S_V + 1], -s[S_V + 2]};
    if (z) {
        innov[0] = z[0] - s[S_V];
        innov[1] = z[1] - s[S_V + 1];
        innov[2] = z[2] - s[S_V + 2];
    }
    double dx[NMAX];
    if (pr->invariant)
        to_invariant(F, 1.0);
    double nis = velocity_update(cov, n, innov, var, dx);
    if (pr->gate > 0.0 && nis > pr->gate)
        return 1;
    apply_dx(F, dx);
    if (pr->invariant)
        to_invariant(F, -1.0);
    s[S_SINCEZ] = 0.0;
    if (s[S_KICKS] > 0.0 || pr->scale_var > 0.0 || pr->roll_var > 0.0)
        grow_kick_cov(F);
    if (k == 1.0 && pr->invariant)
        grow_heading_moment(F);
    return 0;
}

/* ZuptEkf.zero_angular_rate_update */
static void zaru(filt_t *F, const double *gyro)
{
    double *s = F->s;
    double innov[3] = {gyro[0] - s[S_BG], gyro[1] - s[S_BG + 1], gyro[2] - s[S_BG + 2]};
    double dx[NMAX];
    if (F->pr->invariant)
        to_invariant(F, 1.0);
    joseph_select(F->cov, F->pr->n, 9, F->pr->zaru_var, innov, dx);
    apply_dx(F, dx);
    if (F->pr->invariant)
        to_invariant(F, -1.0);
}

/* One accepted, unclipped sample of Navigator._step after a dt (s) within the gap limit: the
 * strapdown step and covariance propagation, the tilt test, the ZUPT (z: its measurement or
 * NULL) and the ZARU. Returns 1 when the ZUPT is gated (state and covariance restored from
 * keep_state / keep_cov: Python navigates the sample), else 0. */
static int nav_row(filt_t *F, double t_k, double dt, const double *gyro, const double *accel,
                   int stance_k, const double *z, double *keep_state, double *keep_cov)
{
    double *state = F->s, *cov = F->cov;
    const params_t *pf = F->pr;
    int n = pf->n;
    if (pf->gate > 0.0 && stance_k) {
        memcpy(keep_state, state, sizeof(double) * S_LEN);
        memcpy(keep_cov, cov, sizeof(double) * n * n);
    }
    state[S_TLAST] = t_k;
    state[S_STEPS] += 1.0;
    int previous = state[S_STANCE] != 0.0;
    state[S_STANCE] = stance_k ? 1.0 : 0.0;
    propagate(F, dt, gyro, accel);
    int st = stance_k;
    if (st && pf->tilt_cos > -1.0) {
        /* the tilt test of Navigator._step: body vertical against the last ZUPT's;
         * S_TILT + 0..6: reference vertical, its time, the samples of the stance that
         * set it, samples refused in this stance, whether this stance set it */
        double *tl = state + S_TILT;
        const double w = state[S_Q], x = state[S_Q + 1], y = state[S_Q + 2], zq = state[S_Q + 3];
        double dx = 2.0 * (x * zq - w * y), dy = 2.0 * (y * zq + w * x),
               dz = 1.0 - 2.0 * (x * x + y * y);
        if (!previous)
            tl[5] = tl[6] = 0.0;
        int keep = 0;
        if (t_k - tl[3] <= pf->tilt_max_s && dx * tl[0] + dy * tl[1] + dz * tl[2] < pf->tilt_cos) {
            tl[5] += 1.0;
            if (tl[5] <= tl[4]) {
                st = 0;
                state[S_TREJ] += 1.0;
                keep = 1;
            } else {
                tl[4] = tl[5];
            }
        } else {
            tl[4] = tl[6] != 0.0 ? tl[4] + 1.0 : 1.0;
        }
        if (!keep) {
            tl[0] = dx;
            tl[1] = dy;
            tl[2] = dz;
            tl[3] = t_k;
            tl[6] = 1.0;
        }
    }
    if (st) {
        if (zupt(F, z)) {
            memcpy(state, keep_state, sizeof(double) * S_LEN);
            memcpy(cov, keep_cov, sizeof(double) * n * n);
            return 1;
        }
        if (pf->zaru)
            zaru(F, gyro);
    }
    return 0;
}

/* ------------------------------------------------------------- Python binding ----------- */

typedef struct {
    Py_buffer view;
    int held;
} buf_t;

/* Release the buffers of b[0 .. count - 1] that were taken (an entry point's epilogue). */
static void release_bufs(buf_t *b, int count)
{
    for (int j = 0; j < count; j++)
        if (b[j].held)
            PyBuffer_Release(&b[j].view);
}

/* kind: 'd' float64, 'i' int64, 'b' one byte (bool) */
static int get_buf_kind(PyObject *obj, buf_t *b, int writable, char kind, Py_ssize_t count,
                        const char *name)
{
    b->held = 0;
    if (obj == Py_None)
        return 0;
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, &b->view, flags) < 0)
        return -1;
    b->held = 1;
    const char *fmt = b->view.format ? b->view.format : "B";
    size_t flen = strlen(fmt);
    char last = flen > 0 ? fmt[flen - 1] : '?';
    Py_ssize_t itemsize = kind == 'b' ? 1 : 8;
    int fmt_ok = kind == 'd' ? last == 'd' : (kind == 'i' ? (last == 'q' || last == 'l') : 1);
    if (!fmt_ok || b->view.itemsize != itemsize || b->view.len != itemsize * count) {
        PyErr_Format(PyExc_ValueError, "_kernel.run: %s must hold %zd items of %zd bytes "
                     "(got %zd bytes, format %s)", name, count, itemsize, b->view.len, fmt);
        return -1;
    }
    return 0;
}

static int get_buf(PyObject *obj, buf_t *b, int writable, Py_ssize_t itemsize, Py_ssize_t count,
                   const char *name)
{
    return get_buf_kind(obj, b, writable, itemsize == 8 ? 'd' : 'b', count, name);
}

static PyObject *kernel_run(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *o[19];
    Py_ssize_t start, stop;
    o[17] = Py_None;
    if (!PyArg_ParseTuple(args, "OOOOOOOOOnnOOOOOOOO|O", &o[0], &o[1], &o[2], &o[3], &o[4],
                          &o[5], &o[6], &o[7], &o[8], &start, &stop, &o[9], &o[10], &o[11],
                          &o[12], &o[13], &o[14], &o[15], &o[16], &o[17]))
        return NULL;
    /* o: state, cov, params, t, gyro, accel, ok, stance, clip | out_pos, out_vel, out_q,
     * out_bg, out_acov, out_vcov, out_pcov, out_cov (or None) | stance velocity (or None) */
    buf_t b[18];
    memset(b, 0, sizeof b);
    PyObject *result = NULL;
    if (get_buf(o[2], &b[2], 0, 8, P_LEN, "params") < 0)
        goto done;
    params_t pr;
    const double *pv = (const double *)b[2].view.buf;
    pr.n = (int)pv[P_N];
    if (pr.n != 9 && pr.n != 15) {
        PyErr_SetString(PyExc_ValueError, "_kernel.run: n_states must be 9 or 15");
        goto done;
    }
    pr.invariant = pv[P_INVARIANT] != 0.0;
    pr.zupt_var = pv[P_ZUPT_VAR];
    pr.zupt_corr = pv[P_ZUPT_CORR];
    pr.scale_var = pv[P_SCALE_VAR];
    pr.stance_vel_var = pv[P_STANCE_VEL_VAR];
    pr.roll_var = pv[P_ROLL_VAR];
    pr.zaru = pv[P_ZARU] != 0.0;
    pr.zaru_var = pv[P_ZARU_VAR];
    pr.max_gap = pv[P_MAX_GAP];
    pr.gate = pv[P_GATE];
    pr.tilt_cos = pv[P_TILT_COS];
    pr.tilt_max_s = pv[P_TILT_MAX_S];
    for (int k = 0; k < NMAX; k++)
        pr.q_rate[k] = k < pr.n ? pv[P_QRATE + k] : 0.0;
    int n = pr.n;
    if (PyObject_GetBuffer(o[3], &b[3].view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0)
        goto done;
    Py_ssize_t rows = b[3].view.len / 8;
    PyBuffer_Release(&b[3].view);
    if (start < 0 || stop > rows || start > stop) {
        PyErr_SetString(PyExc_ValueError, "_kernel.run: bad row range");
        goto done;
    }
    static const char *names[18] = {"state", "cov", "params", "t", "gyro", "accel", "ok",
                                    "stance", "clip", "out_pos", "out_vel", "out_q", "out_bg",
                                    "out_acov", "out_vcov", "out_pcov", "out_cov",
                                    "stance_velocity"};
    const Py_ssize_t size[18] = {8, 8, 8, 8, 8, 8, 1, 1, 1, 8, 8, 8, 8, 8, 8, 8, 8, 8};
    const Py_ssize_t count[18] = {S_LEN, n * n, P_LEN, rows, rows * 3, rows * 3, rows, rows,
                                  rows, rows * 3, rows * 3, rows * 4, rows * 3, rows * 9,
                                  rows * 9, rows * 9, rows * n * n, rows * 3};
    for (int k = 0; k < 18; k++) {
        if (k == 2)
            continue;
        if (k < 16 && o[k] == Py_None) {
            PyErr_Format(PyExc_TypeError, "_kernel.run: %s must not be None", names[k]);
            goto done;
        }
        if (get_buf(o[k], &b[k], k == 0 || k == 1 || (k >= 9 && k < 17), size[k], count[k],
                    names[k]) < 0)
            goto done;
    }
    double *state = (double *)b[0].view.buf, *cov = (double *)b[1].view.buf;
    const double *t = (const double *)b[3].view.buf, *gyro = (const double *)b[4].view.buf;
    const double *accel = (const double *)b[5].view.buf;
    const unsigned char *ok = (const unsigned char *)b[6].view.buf;
    const unsigned char *stance = (const unsigned char *)b[7].view.buf;
    const unsigned char *clip = (const unsigned char *)b[8].view.buf;
    double *o_pos = (double *)b[9].view.buf, *o_vel = (double *)b[10].view.buf;
    double *o_q = (double *)b[11].view.buf, *o_bg = (double *)b[12].view.buf;
    double *o_acov = (double *)b[13].view.buf, *o_vcov = (double *)b[14].view.buf;
    double *o_pcov = (double *)b[15].view.buf;
    double *o_cov = b[16].held ? (double *)b[16].view.buf : NULL;
    const double *svel = b[17].held ? (const double *)b[17].view.buf : NULL;
    filt_t F = {state, cov, &pr};
    Py_ssize_t k = start;
    /* the state before a stance sample, restored if its ZUPT is gated (Python does it) */
    double keep_state[S_LEN], keep_cov[NMAX * NMAX];
    Py_BEGIN_ALLOW_THREADS
    for (; k < stop; k++) {
        if (ok[k]) {
            if (clip[k])
                break;
            double dt = t[k] - state[S_TLAST];
            if (dt > pr.max_gap)
                break;
            const double *z = NULL;
            if (svel && stance[k] && (svel[3 * k] != 0.0 || svel[3 * k + 1] != 0.0
                                      || svel[3 * k + 2] != 0.0)) {
                if (pr.invariant)
                    break; /* H = [-[z x] I 0]: the Python step */
                z = svel + 3 * k;
            }
            if (nav_row(&F, t[k], dt, gyro + 3 * k, accel + 3 * k, stance[k], z, keep_state,
                        keep_cov))
                break;
        }
        memcpy(o_pos + 3 * k, state + S_P, 3 * sizeof(double));
        memcpy(o_vel + 3 * k, state + S_V, 3 * sizeof(double));
        memcpy(o_q + 4 * k, state + S_Q, 4 * sizeof(double));
        if (n == 15)
            memcpy(o_bg + 3 * k, state + S_BG, 3 * sizeof(double));
        else
            memset(o_bg + 3 * k, 0, 3 * sizeof(double));
        for (int r = 0; r < 3; r++)
            for (int c = 0; c < 3; c++) {
                o_acov[9 * k + 3 * r + c] = cov[r * n + c];
                o_vcov[9 * k + 3 * r + c] = cov[(3 + r) * n + 3 + c];
                o_pcov[9 * k + 3 * r + c] = cov[(6 + r) * n + 6 + c];
            }
        if (o_cov)
            memcpy(o_cov + (size_t)k * n * n, cov, sizeof(double) * n * n);
    }
    Py_END_ALLOW_THREADS
    result = PyLong_FromSsize_t(k);
done:
    release_bufs(b, 18);
    return result;
}

/* ------------------------------------------------------ footfall stance decisions ------ */
/* detectors.FootfallThreshold.decide and _onset, with its DurationFilter, operation by operation.
 * The four monotonic deques are ring buffers of capacity cap (head, length in the int state).
 * int state (int64): FI_* ; float state (float64): FF_* (layout shared with kernel.py). */
enum {
    FI_MAXH = 0, FI_STAND, FI_HORIZON, FI_LEARN, FI_STANCEN, FI_INSTANCE, FI_RUN, FI_SINCE,
    FI_MINST, FI_MINSW, FI_MAXFL, FI_K, FI_PERIOD, FI_MINP, FI_MAXP, FI_NONS, FI_ONS0,
    FI_CAP = FI_ONS0 + 4, FI_LOWH, FI_LOWN, FI_HIGHH, FI_HIGHN, FI_LEN
};
enum { FF_FLOOR = 0, FF_K, FF_RHO, FF_CONTRAST, FF_INVSW2, FF_STRIDES, FF_THRESHOLD, FF_LEN };

typedef struct {
    int64_t *idx;
    double *val;
    int64_t cap, head, len;
} ring_t;

/* the slot of the j-th entry, 0 <= j <= len <= cap (head < cap: no division) */
static inline int64_t ring_pos(const ring_t *r, int64_t j)
{
    int64_t p = r->head + j;
    return p >= r->cap ? p - r->cap : p;
}
static inline void ring_push(ring_t *r, int64_t i, double v)
{
    int64_t p = ring_pos(r, r->len);
    r->idx[p] = i;
    r->val[p] = v;
    r->len++;
}

static void footfall_onset(int64_t *si, const double *sf, int64_t k)
{
    int64_t *ons = si + FI_ONS0;
    if (si[FI_NONS] == 4) {
        ons[0] = ons[1];
        ons[1] = ons[2];
        ons[2] = ons[3];
        si[FI_NONS] = 3;
    }
    ons[si[FI_NONS]++] = k;
    if (si[FI_NONS] < 2)
        return;
    int64_t best = -1;
    for (int64_t j = 0; j + 1 < si[FI_NONS]; j++) {
        int64_t gap = ons[j + 1] - ons[j];
        if (si[FI_MINP] <= gap && gap <= si[FI_MAXP] && (best < 0 || gap < best))
            best = gap;
    }
    if (best >= 0) {
        si[FI_PERIOD] = best;
        double h = nearbyint(sf[FF_STRIDES] * (double)best); /* Python's round */
        si[FI_HORIZON] = h < 1.0 ? 1 : (int64_t)h;
    }
}

/* FootfallThreshold.decide's loop state (the int / float states' working copies, the rings) */
typedef struct {
    double floor_, kk, rho, contrast, inv_sw2, threshold;
    int64_t max_h, stand, horizon, learn_until, stance_n, in_stance, run, since, min_st, min_sw,
        max_fl, k, cap;
    ring_t low, high;
} foot_t;

static void foot_load(foot_t *f, const int64_t *si, const double *sf, const ring_t *low,
                      const ring_t *high)
{
    f->floor_ = sf[FF_FLOOR];
    f->kk = sf[FF_K];
    f->rho = sf[FF_RHO];
    f->contrast = sf[FF_CONTRAST];
    f->inv_sw2 = sf[FF_INVSW2];
    f->threshold = sf[FF_THRESHOLD];
    f->max_h = si[FI_MAXH];
    f->stand = si[FI_STAND];
    f->horizon = si[FI_HORIZON];
    f->learn_until = si[FI_LEARN];
    f->stance_n = si[FI_STANCEN];
    f->in_stance = si[FI_INSTANCE];
    f->run = si[FI_RUN];
    f->since = si[FI_SINCE];
    f->min_st = si[FI_MINST];
    f->min_sw = si[FI_MINSW];
    f->max_fl = si[FI_MAXFL];
    f->k = si[FI_K];
    f->cap = si[FI_CAP];
    f->low = *low;
    f->high = *high;
}

static void foot_store(const foot_t *f, int64_t *si, double *sf)
{
    si[FI_HORIZON] = f->horizon;
    si[FI_LEARN] = f->learn_until;
    si[FI_STANCEN] = f->stance_n;
    si[FI_INSTANCE] = f->in_stance;
    si[FI_RUN] = f->run;
    si[FI_SINCE] = f->since;
    si[FI_K] = f->k;
    si[FI_LOWH] = f->low.head;
    si[FI_LOWN] = f->low.len;
    si[FI_HIGHH] = f->high.head;
    si[FI_HIGHN] = f->high.len;
    sf[FF_THRESHOLD] = f->threshold;
}

/* One sample of FootfallThreshold.decide (statistic, |w|^2): its stance decision. */
static int foot_step(foot_t *f, int64_t *si, const double *sf, double stat, double w2)
{
    ring_t *low = &f->low, *high = &f->high;
    int64_t k = f->k, cap = f->cap;
    double threshold;
    while (low->len && low->val[ring_pos(low, low->len - 1)] >= stat)
        low->len--;
    ring_push(low, k, stat);
    double term = w2 * f->inv_sw2;
    while (high->len && high->val[ring_pos(high, high->len - 1)] <= term)
        high->len--;
    ring_push(high, k, term);
    if (low->idx[low->head] <= k - f->max_h) {
        low->head = low->head + 1 == cap ? 0 : low->head + 1;
        low->len--;
    }
    if (high->idx[high->head] <= k - f->max_h) {
        high->head = high->head + 1 == cap ? 0 : high->head + 1;
        high->len--;
    }
    int64_t start = k - f->horizon, j = 0;
    while (high->idx[ring_pos(high, j)] <= start)
        j++;
    double swing = high->val[ring_pos(high, j)];
    if (k < f->learn_until) {
        threshold = f->contrast * swing;
    } else {
        j = 0;
        while (low->idx[ring_pos(low, j)] <= start)
            j++;
        threshold = f->kk * low->val[ring_pos(low, j)];
        if (threshold > f->rho * swing)
            threshold = f->rho * swing;
    }
    if (threshold < f->floor_)
        threshold = f->floor_;
    if (f->in_stance) {
        if (stat < threshold) {
            f->stance_n += 1;
        } else {
            f->in_stance = 0;
            f->run = 0;
            f->since = 1;
            if (f->stance_n >= f->stand) {
                f->learn_until = k + f->horizon;
                low->len = 0;
                si[FI_NONS] = 0;
            }
        }
    } else {
        f->since += 1;
        f->run = stat < threshold ? f->run + 1 : 0;
        if (f->run >= f->min_st && (f->since - 1 <= f->max_fl || f->since > f->min_sw)) {
            f->in_stance = 1;
            f->stance_n = 1;
            footfall_onset(si, sf, k);
            f->horizon = si[FI_HORIZON];
        }
    }
    f->threshold = threshold;
    f->k = k + 1;
    return (int)f->in_stance;
}

static PyObject *kernel_footfall(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *o[9];
    if (!PyArg_ParseTuple(args, "OOOOOOOOO", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &o[6],
                          &o[7], &o[8]))
        return NULL;
    /* si, sf, low_i, low_v, high_i, high_v, stats, w2s, out */
    buf_t b[9];
    memset(b, 0, sizeof b);
    PyObject *result = NULL;
    if (get_buf_kind(o[0], &b[0], 1, 'i', FI_LEN, "int state") < 0)
        goto done;
    if (get_buf_kind(o[1], &b[1], 1, 'd', FF_LEN, "float state") < 0)
        goto done;
    int64_t *si = (int64_t *)b[0].view.buf;
    double *sf = (double *)b[1].view.buf;
    int64_t cap = si[FI_CAP];
    if (PyObject_GetBuffer(o[6], &b[6].view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0)
        goto done;
    Py_ssize_t n = b[6].view.len / 8;
    PyBuffer_Release(&b[6].view);
    static const char *names[9] = {"", "", "low_i", "low_v", "high_i", "high_v", "stats",
                                   "w2s", "out"};
    const Py_ssize_t counts[9] = {0, 0, cap, cap, cap, cap, n, n, n};
    static const char kinds[9] = {'i', 'd', 'i', 'd', 'i', 'd', 'd', 'd', 'b'};
    for (int j = 2; j < 9; j++)
        if (get_buf_kind(o[j], &b[j], j <= 5 || j == 8, kinds[j], counts[j], names[j]) < 0)
            goto done;
    if (cap < si[FI_MAXH] + 2 || si[FI_LOWN] > cap || si[FI_HIGHN] > cap) {
        PyErr_SetString(PyExc_ValueError, "_kernel.footfall: ring buffers too small");
        goto done;
    }
    ring_t low = {(int64_t *)b[2].view.buf, (double *)b[3].view.buf, cap, si[FI_LOWH],
                  si[FI_LOWN]};
    ring_t high = {(int64_t *)b[4].view.buf, (double *)b[5].view.buf, cap, si[FI_HIGHH],
                   si[FI_HIGHN]};
    const double *stats = (const double *)b[6].view.buf, *w2s = (const double *)b[7].view.buf;
    unsigned char *out = (unsigned char *)b[8].view.buf;
    foot_t f;
    foot_load(&f, si, sf, &low, &high);
    for (Py_ssize_t m = 0; m < n; m++)
        out[m] = (unsigned char)foot_step(&f, si, sf, stats[m], w2s[m]);
    foot_store(&f, si, sf);
    result = Py_None;
    Py_INCREF(result);
done:
    release_bufs(b, 9);
    return result;
}

/* ------------------------------------------------------------------- row sigmas -------- */
/* pipeline.Navigator._sigmas_rows in one pass over the rows of a `run` call, operation by
 * operation (the same sums in the same order as its numpy expressions): the row's walking
 * direction and ZUPT rate k from its gait estimate, analytic_bridge.directional_sigmas of the
 * position covariance block and, for aligned rows with k not NaN and a footfall table,
 * PathBound.moment_batch (heading_moment_m2_s) and path_sigmas_m. Constants SG_*. */
enum { SG_START = 0, SG_T0, SG_P0N, SG_P0E, SG_ARW, SG_PSI0, SG_BIAS, SG_TABLE, SG_LEN };

/* np.sqrt(np.maximum(v, 0.0)) (NaN stays NaN) */
static inline double sqrt_clamped(double v) { return sqrt(v < 0.0 ? 0.0 : v); }

/* One row of Navigator._sigmas_rows (c: the constants SG_*; t s; the position covariance's
 * entries nn, ne, ee m^2; pos m; the walking direction; the ZUPT rate k m^2/s; r: the footfall's
 * accumulators (PathBound.table row), NULL before navigation starts): out = (par, perp, a_par,
 * a_perp) m */
static void row_sigma(const double *c, double ti, int aligned, double p_nn, double p_ne,
                      double p_ee, const double *pos, double dn, double de, double k,
                      const double *r, double *out)
{
    const double start = c[SG_START], t0 = c[SG_T0], p0n = c[SG_P0N], p0e = c[SG_P0E];
    const double arw = c[SG_ARW], psi0 = c[SG_PSI0], bias = c[SG_BIAS];
    const double a2 = arw * arw, p2 = psi0 * psi0, b2 = bias * bias;
    const double nn = dn * dn, ee = de * de, ne2 = 2.0 * dn * de;
    double var_par = nn * p_nn + ne2 * p_ne + ee * p_ee;
    double var_perp = ee * p_nn - ne2 * p_ne + nn * p_ee;
    if (aligned) {
        out[0] = sqrt_clamped(var_par);
        out[1] = sqrt_clamped(var_perp);
    } else {
        out[0] = out[1] = NAN;
    }
    out[2] = out[3] = NAN;
    if (r == NULL || !aligned || isnan(k))
        return;
    /* PathBound.moment_batch: np.maximum(t, start) (NaN if either is), relative */
    const double tt = (isnan(ti) || isnan(start)) ? NAN : (ti >= start ? ti : start);
    const double tr = tt - t0, pn = pos[0] - p0n, pe = pos[1] - p0e;
    /* heading_moment_m2_s(with_first=True) from the footfall's accumulators */
    const double seg_t = r[0], an = r[1], ae = r[2];
    const double d = tr - seg_t;
    const double s1n = r[3] + d * (an + pn) / 2.0;
    const double s1e = r[4] + d * (ae + pe) / 2.0;
    const double s2nn = r[5] + d * (an * an + an * pn + pn * pn) / 3.0;
    const double s2ee = r[7] + d * (ae * ae + ae * pe + pe * pe) / 3.0;
    const double s2ne = r[6] + d * (an * ae + (an * pe + pn * ae) / 2.0 + pn * pe) / 3.0;
    const double m_nn = tr * pn * pn - 2.0 * pn * s1n + s2nn;
    const double m_ee = tr * pe * pe - 2.0 * pe * s1e + s2ee;
    const double m_ne = tr * pn * pe - pn * s1e - pe * s1n + s2ne;
    const double mn = tr * pn - s1n, me = tr * pe - s1e;
    /* path_sigmas_m */
    const double kt = k * tr;
    const double across = nn * m_nn + ne2 * m_ne + ee * m_ee;
    const double along = ee * m_nn - ne2 * m_ne + nn * m_ee;
    const double r_u = dn * pn + de * pe, r_q = -de * pn + dn * pe;
    double vp = kt + a2 * along + p2 * r_q * r_q;
    double vq = kt + a2 * across + p2 * r_u * r_u;
    if (bias != 0.0) {
        const double m_u = dn * mn + de * me, m_q = -de * mn + dn * me;
        vp = vp + b2 * m_q * m_q;
        vq = vq + b2 * m_u * m_u;
    }
    out[2] = sqrt_clamped(vp);
    out[3] = sqrt_clamped(vq);
}

static PyObject *kernel_sigmas(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *o[15];
    if (!PyArg_ParseTuple(args, "OOOOOOOOOOOOOOO", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5],
                          &o[6], &o[7], &o[8], &o[9], &o[10], &o[11], &o[12], &o[13], &o[14]))
        return NULL;
    /* consts, t (N), aligned (N) bool, pcov (N, 3, 3), pos (N, 3), row (N) int64 into the V
     * estimates' dirs (V, 2) and rates (V), footfall count (N) int64 into table (F, 8) |
     * out: par, perp, a_par, a_perp (N), direction (N, 2) */
    buf_t b[15];
    memset(b, 0, sizeof b);
    PyObject *result = NULL;
    Py_ssize_t len[3];
    const int sized[3] = {1, 7, 9};
    for (int j = 0; j < 3; j++) {
        if (PyObject_GetBuffer(o[sized[j]], &b[sized[j]].view, PyBUF_C_CONTIGUOUS) < 0)
            goto done;
        len[j] = b[sized[j]].view.len / 8;
        PyBuffer_Release(&b[sized[j]].view);
    }
    Py_ssize_t n = len[0], nv = len[1], nf = len[2] / 8;
    static const char *names[15] = {"consts", "t", "aligned", "pcov", "pos", "row", "dirs",
                                    "rates", "foot", "table", "par", "perp", "a_par", "a_perp",
                                    "direction"};
    const Py_ssize_t counts[15] = {SG_LEN, n, n, 9 * n, 3 * n, n, 2 * nv, nv, n, 8 * nf, n, n,
                                   n, n, 2 * n};
    static const char kinds[15] = {'d', 'd', 'b', 'd', 'd', 'i', 'd', 'd', 'i', 'd', 'd', 'd',
                                   'd', 'd', 'd'};
    for (int j = 0; j < 15; j++)
        if (get_buf_kind(o[j], &b[j], j >= 10, kinds[j], counts[j], names[j]) < 0)
            goto done;
    const double *c = (const double *)b[0].view.buf, *t = (const double *)b[1].view.buf;
    const unsigned char *aligned = (const unsigned char *)b[2].view.buf;
    const double *pcov = (const double *)b[3].view.buf, *pos = (const double *)b[4].view.buf;
    const int64_t *row = (const int64_t *)b[5].view.buf, *foot = (const int64_t *)b[8].view.buf;
    const double *dirs = (const double *)b[6].view.buf, *rates = (const double *)b[7].view.buf;
    const double *table = (const double *)b[9].view.buf;
    double *o_par = (double *)b[10].view.buf, *o_perp = (double *)b[11].view.buf;
    double *o_apar = (double *)b[12].view.buf, *o_aperp = (double *)b[13].view.buf;
    double *o_dir = (double *)b[14].view.buf;
    for (Py_ssize_t i = 0; i < n; i++)
        if (row[i] < 0 || row[i] >= nv || (c[SG_TABLE] != 0.0 && (foot[i] < 0 || foot[i] >= nf))) {
            PyErr_SetString(PyExc_ValueError, "_kernel.sigmas: row or footfall out of range");
            goto done;
        }
    const int has_table = c[SG_TABLE] != 0.0;
    for (Py_ssize_t i = 0; i < n; i++) {
        const double dn = dirs[2 * row[i]], de = dirs[2 * row[i] + 1];
        o_dir[2 * i] = dn;
        o_dir[2 * i + 1] = de;
        double out[4];
        row_sigma(c, t[i], aligned[i], pcov[9 * i], pcov[9 * i + 1], pcov[9 * i + 4],
                  pos + 3 * i, dn, de, rates[row[i]], has_table ? table + 8 * foot[i] : NULL,
                  out);
        o_par[i] = out[0];
        o_perp[i] = out[1];
        o_apar[i] = out[2];
        o_aperp[i] = out[3];
    }
    result = Py_None;
    Py_INCREF(result);
done:
    release_bufs(b, 15);
    return result;
}

/* ------------------------------------------------------------ learnt gyro ceilings ----- */
/* input_gate.InputGate._ceiling_flags: for each given accepted sample, InputGate._gyro_clip
 * with its three GyroCeiling.update (and _end_excursion) and shared_clip_level_rad_s,
 * operation by operation. Per axis: int state CI_* (int64), float state CF_* (float64), the
 * flat-top levels per sign (2 x CL_MAX) and the window (t, |rate|) in [head, head + len) of a
 * linear buffer of capacity cap (>= len + rows: the window grows by one sample at most per
 * row). Global floats CG_* after the three axes' float states (CG_PEAK: the largest |rate| so
 * far, InputGate.gyro_peak_rad_s, read and written). */
enum { CI_SIGN = 0, CI_DONE, CI_CAND_OK, CI_CEIL_OK0, CI_CEIL_OK1, CI_NLEV0, CI_NLEV1,
       CI_WHEAD, CI_WLEN, CI_LEN };
enum { CF_MIN = 0, CF_TOL, CF_FLAT, CF_CEIL0, CF_CEIL1, CF_BEFORE, CF_CAND, CF_LEN };
/* input_gate.FLAT_MIN_SAMPLES: the fewest samples of a flat top */
#define FLAT_MIN_SAMPLES 4
/* input_gate.CEILING_TOPS: flat tops at one level that make it the ceiling */
#define CEILING_TOPS 1
enum { CG_RANGE = 0, CG_BAND, CG_REFUTED, CG_SLACK, CG_CLIP_BAND, CG_PEAK, CG_LEN };
#define CL_MAX 8

typedef struct {
    int64_t *si;
    double *sf, *lev, *wt, *wv;
} ceil_t;

/* GyroCeiling._end_excursion */
static void ceiling_end_excursion(ceil_t *c)
{
    int64_t *si = c->si;
    double *sf = c->sf;
    double level = sf[CF_CAND];
    int has = (int)si[CI_CAND_OK];
    int64_t s = si[CI_SIGN];
    si[CI_CAND_OK] = 0;
    si[CI_SIGN] = -1;
    if (!has)
        return;
    double *seen = c->lev + s * CL_MAX;
    int64_t *nseen = si + CI_NLEV0 + s;
    double tol = sf[CF_TOL];
    int64_t same = 0;
    for (int64_t j = 0; j < *nseen; j++)
        if (fabs(level - seen[j]) <= tol * seen[j])
            same++;
    if (same + 1 >= CEILING_TOPS) {
        sf[CF_CEIL0 + s] = level;
        si[CI_CEIL_OK0 + s] = 1;
        return;
    }
    if (*nseen == CL_MAX) { /* del seen[:-8] after the append */
        memmove(seen, seen + 1, sizeof(double) * (CL_MAX - 1));
        *nseen = CL_MAX - 1;
    }
    seen[(*nseen)++] = level;
}

/* GyroCeiling.update: 1 if this sample is clipped at the learnt ceiling of its sign */
static int ceiling_update(ceil_t *c, double v, double prev_abs, double t, const double *g)
{
    int64_t *si = c->si;
    double *sf = c->sf;
    double av = fabs(v);
    double min_rad_s = sf[CF_MIN];
    if (av < min_rad_s) {
        if (si[CI_SIGN] >= 0)
            ceiling_end_excursion(c);
        return 0;
    }
    int64_t s = v >= 0.0 ? 0 : 1;
    if (si[CI_CEIL_OK0 + s]) {
        double ceiling = sf[CF_CEIL0 + s];
        if (av <= ceiling * g[CG_REFUTED])
            return av >= ceiling * (1.0 - g[CG_CLIP_BAND]);
        si[CI_CEIL_OK0 + s] = 0;
        si[CI_NLEV0 + s] = 0;
    }
    if (si[CI_SIGN] != s || prev_abs < min_rad_s) {
        if (si[CI_SIGN] >= 0)
            ceiling_end_excursion(c);
        si[CI_SIGN] = s;
        si[CI_DONE] = 0;
        sf[CF_BEFORE] = prev_abs;
        si[CI_WHEAD] += si[CI_WLEN];
        si[CI_WLEN] = 0;
    }
    double tol = sf[CF_TOL];
    if (si[CI_CAND_OK] && av > sf[CF_CAND] * (1.0 + tol))
        si[CI_CAND_OK] = 0;
    int64_t head = si[CI_WHEAD];
    c->wt[head + si[CI_WLEN]] = t;
    c->wv[head + si[CI_WLEN]] = av;
    si[CI_WLEN] += 1;
    double lo, hi;
    for (;;) {
        const double *w = c->wv + si[CI_WHEAD];
        lo = hi = w[0];
        for (int64_t j = 1; j < si[CI_WLEN]; j++) {
            if (w[j] < lo)
                lo = w[j];
            if (w[j] > hi)
                hi = w[j];
        }
        if (!(hi - lo > tol * av))
            break;
        sf[CF_BEFORE] = w[0];
        si[CI_WHEAD] += 1;
        si[CI_WLEN] -= 1;
        si[CI_DONE] = 0;
    }
    head = si[CI_WHEAD];
    if (!si[CI_DONE] && sf[CF_BEFORE] < c->wv[head] && si[CI_WLEN] >= FLAT_MIN_SAMPLES
        && t - c->wt[head] >= sf[CF_FLAT] * (1.0 - g[CG_SLACK])) {
        si[CI_DONE] = 1;
        si[CI_CAND_OK] = 1;
        sf[CF_CAND] = 0.5 * (lo + hi);
    }
    return 0;
}

/* InputGate._refute_ceilings: one full scale, the peak so far refutes a ceiling below it */
static void ceiling_refute(ceil_t *c, double *g, double rate_abs)
{
    if (rate_abs > g[CG_PEAK])
        g[CG_PEAK] = rate_abs;
    double peak = g[CG_PEAK];
    for (int a = 0; a < 3; a++)
        for (int s = 0; s < 2; s++)
            if (c[a].si[CI_CEIL_OK0 + s] && peak > g[CG_REFUTED] * c[a].sf[CF_CEIL0 + s]) {
                c[a].si[CI_CEIL_OK0 + s] = 0;
                c[a].si[CI_NLEV0 + s] = 0;
            }
}

/* InputGate.shared_clip_level_rad_s */
static double ceiling_shared_level(const ceil_t *c, const double *g)
{
    if (g[CG_BAND] <= 0.0)
        return INFINITY;
    double lowest = INFINITY;
    for (int a = 0; a < 3; a++)
        for (int s = 0; s < 2; s++)
            if (c[a].si[CI_CEIL_OK0 + s] && c[a].sf[CF_CEIL0 + s] < lowest)
                lowest = c[a].sf[CF_CEIL0 + s];
    return lowest * (1.0 - g[CG_BAND]);
}

/* InputGate._gyro_clip of one accepted sample (gk rad/s, prev the |rate| of the one before):
 * the per-axis clip flags into flags[3]; returns whether any is set */
static int gyro_clip(ceil_t *c, double *glob, const double *gk, const double *prev,
                     double t, int *flags)
{
    double gr = glob[CG_RANGE];
    double a0 = fabs(gk[0]), a1 = fabs(gk[1]), a2 = fabs(gk[2]);
    double mx = a0; /* max(a0, a1, a2) */
    if (a1 > mx)
        mx = a1;
    if (a2 > mx)
        mx = a2;
    ceiling_refute(c, glob, mx);
    int own[3];
    for (int a = 0; a < 3; a++)
        own[a] = ceiling_update(&c[a], gk[a], prev[a], t, glob);
    ceiling_refute(c, glob, 0.0);
    double shared = ceiling_shared_level(c, glob);
    if (shared != INFINITY) /* at the shared level, only a flat step is clipped */
        for (int a = 0; a < 3; a++)
            own[a] = own[a] || (fabs(gk[a]) >= shared
                                && fabs(fabs(gk[a]) - prev[a]) <= c[a].sf[CF_TOL] * fabs(gk[a])
                                && !c[a].si[CI_CEIL_OK0 + (gk[a] >= 0.0 ? 0 : 1)]);
    flags[0] = a0 >= gr || own[0];
    flags[1] = a1 >= gr || own[1];
    flags[2] = a2 >= gr || own[2];
    return flags[0] || flags[1] || flags[2];
}

static PyObject *kernel_ceilings(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *o[9];
    Py_ssize_t cap;
    if (!PyArg_ParseTuple(args, "OOOOOnOOOO", &o[0], &o[1], &o[2], &o[3], &o[4], &cap, &o[5],
                          &o[6], &o[7], &o[8]))
        return NULL;
    /* int state, float state, levels, window t, window |rate|, cap | gyro, t, prev, out */
    buf_t b[9];
    memset(b, 0, sizeof b);
    PyObject *result = NULL;
    if (PyObject_GetBuffer(o[6], &b[6].view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0)
        goto done;
    Py_ssize_t m = b[6].view.len / 8;
    PyBuffer_Release(&b[6].view);
    static const char *names[9] = {"int state", "float state", "levels", "window t",
                                   "window rate", "gyro", "t", "prev", "out"};
    const Py_ssize_t counts[9] = {3 * CI_LEN, 3 * CF_LEN + CG_LEN, 3 * 2 * CL_MAX, 3 * cap,
                                  3 * cap, 3 * m, m, 3 * m, 3 * m};
    static const char kinds[9] = {'i', 'd', 'd', 'd', 'd', 'd', 'd', 'd', 'b'};
    for (int j = 0; j < 9; j++)
        if (get_buf_kind(o[j], &b[j], j <= 4 || j == 8, kinds[j], counts[j], names[j]) < 0)
            goto done;
    int64_t *si = (int64_t *)b[0].view.buf;
    double *sf = (double *)b[1].view.buf;
    double *glob = sf + 3 * CF_LEN;
    ceil_t c[3];
    for (int a = 0; a < 3; a++) {
        c[a] = (ceil_t){si + a * CI_LEN, sf + a * CF_LEN, (double *)b[2].view.buf + a * 2 * CL_MAX,
                        (double *)b[3].view.buf + a * cap, (double *)b[4].view.buf + a * cap};
        if (c[a].si[CI_WHEAD] < 0 || c[a].si[CI_WHEAD] + c[a].si[CI_WLEN] + m > cap
            || c[a].si[CI_NLEV0] > CL_MAX || c[a].si[CI_NLEV1] > CL_MAX) {
            PyErr_SetString(PyExc_ValueError, "_kernel.ceilings: window or levels too small");
            goto done;
        }
    }
    const double *gyro = (const double *)b[5].view.buf, *t = (const double *)b[6].view.buf;
    const double *prev = (const double *)b[7].view.buf;
    unsigned char *out = (unsigned char *)b[8].view.buf;
    for (Py_ssize_t k = 0; k < m; k++) {
        int flags[3];
        gyro_clip(c, glob, gyro + 3 * k, prev + 3 * k, t[k], flags);
        out[3 * k] = (unsigned char)flags[0];
        out[3 * k + 1] = (unsigned char)flags[1];
        out[3 * k + 2] = (unsigned char)flags[2];
    }
    result = Py_None;
    Py_INCREF(result);
done:
    release_bufs(b, 9);
    return result;
}

/* ------------------------------------------------------ the per-sample stream ---------- */
/* `Navigator.feed`'s common case in one call (pipeline.Navigator._fast_*): an in-order, finite
 * sample within the hard limits, below the gyro clip search level and the accelerometer's full
 * scale (InputGate.check / _admit, which then only advance the clock: the gate's ``accepted``
 * and ``t_last_s`` are written here, its rate window appended), the window statistic and the
 * footfall decision (detectors.StreamingDetector.update, FootfallThreshold.decide), the filter
 * step of Navigator._step (nav_row) and GaitEstimator.update where it only counts. Anything
 * else is handed back to Python before any state changed (or, for a gated ZUPT, after the
 * detector: the caller navigates the sample from its decision on). The state lives in numpy
 * arrays shared with Python (held here for the stream's life): the filter state (S_*) and
 * covariance, the footfall states (FI_*, FF_*, rings), the detector's window terms and the
 * misc state X_* (layout shared with kernel.py). */
enum {
    X_GT = 0, X_ACC, X_BLOCK, X_CAND, X_GH, X_AH, X_AR, X_JMIN, X_W, X_DLEN,
    X_DHEAD, X_G, X_INVSA2, X_INVSW2, X_LASTSTAT, X_WAS, X_ENDT_OK, X_ENDT, X_ONSET_OK, X_MERGE,
    X_GSAMP, X_GSTANCE, X_HN, X_HHEAD, X_DEC, X_HIST, X_PREV = X_HIST + 12, X_CMIN = X_PREV + 3,
    X_GR, X_WCAP, X_LEN
};
/* Stream.feed / navigate results */
enum { R_DONE = 0, R_PYTHON = 1, R_GAIT = 2, R_GATE = 3, R_DECIDED = 5, R_CLIPPED = 6,
       R_NON_FINITE = 7, R_LATE = 8, R_BEYOND = 9 };
#define ST_NARR 15

typedef struct {
    PyObject_HEAD
    Py_buffer view[ST_NARR];
    int nviews;
    params_t pr;
    double *s, *cov, *x, *terms, *ff;
    int64_t *fi;
    ring_t low, high;
    ceil_t ceil[3]; /* the gate's learnt gyro ceilings (GyroCeiling), window capacity X_WCAP */
    double *glob;   /* their shared constants (CG_*) */
    double keep_state[S_LEN], keep_cov[NMAX * NMAX];
    PyObject *gate, *append, *t_obj; /* the InputGate, its rate window's append, its t_last_s */
} stream_t;

static PyObject *str_accepted, *str_t_last_s, *str_saturated, *str_last_clip, *str_count_clip;
static PyObject *str_rejections, *str_non_finite, *str_late, *str_beyond;

/* The stream refers to the gate, whose navigator holds the stream: a cycle the collector
 * must see through (tp_traverse) and can break (tp_clear: the calls then raise). */
static int stream_traverse(stream_t *S, visitproc visit, void *arg)
{
    Py_VISIT(S->gate);
    Py_VISIT(S->append);
    Py_VISIT(S->t_obj);
    for (int j = 0; j < S->nviews; j++)
        Py_VISIT(S->view[j].obj);
    return 0;
}

static int stream_clear(stream_t *S)
{
    Py_CLEAR(S->gate);
    Py_CLEAR(S->append);
    Py_CLEAR(S->t_obj);
    return 0;
}

static int stream_cleared(const stream_t *S)
{
    if (S->gate != NULL)
        return 0;
    PyErr_SetString(PyExc_RuntimeError, "_kernel.Stream: cleared by the garbage collector");
    return 1;
}

static void stream_dealloc(stream_t *S)
{
    PyObject_GC_UnTrack(S);
    for (int j = 0; j < S->nviews; j++)
        PyBuffer_Release(&S->view[j]);
    S->nviews = 0;
    stream_clear(S);
    Py_TYPE(S)->tp_free((PyObject *)S);
}

static int stream_buf(stream_t *S, PyObject *obj, char kind, Py_ssize_t count, const char *name,
                      void **ptr)
{
    buf_t b;
    if (get_buf_kind(obj, &b, 1, kind, count, name) < 0) {
        if (b.held)
            PyBuffer_Release(&b.view);
        return -1;
    }
    if (!b.held) {
        PyErr_Format(PyExc_TypeError, "_kernel.Stream: %s must not be None", name);
        return -1;
    }
    S->view[S->nviews++] = b.view;
    *ptr = b.view.buf;
    return 0;
}

/* Stream(params, state, cov, misc, terms, fi, ff, low_i, low_v, high_i, high_v, gate, append,
 * t_last, ceiling int state, ceiling float state, levels, window t, window |rate|) */
static PyObject *stream_new(PyTypeObject *type, PyObject *args, PyObject *kw)
{
    (void)kw;
    PyObject *o[19];
    if (!PyArg_ParseTuple(args, "OOOOOOOOOOOOOOOOOOO", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5],
                          &o[6], &o[7], &o[8], &o[9], &o[10], &o[11], &o[12], &o[13], &o[14],
                          &o[15], &o[16], &o[17], &o[18]))
        return NULL;
    stream_t *S = (stream_t *)type->tp_alloc(type, 0);
    if (S == NULL)
        return NULL;
    buf_t pb;
    if (get_buf(o[0], &pb, 0, 8, P_LEN, "params") < 0 || !pb.held) {
        if (pb.held)
            PyBuffer_Release(&pb.view);
        else if (!PyErr_Occurred())
            PyErr_SetString(PyExc_TypeError, "_kernel.Stream: params must not be None");
        Py_DECREF(S);
        return NULL;
    }
    const double *pv = (const double *)pb.view.buf;
    params_t *pr = &S->pr;
    pr->n = (int)pv[P_N];
    pr->invariant = pv[P_INVARIANT] != 0.0;
    pr->zupt_var = pv[P_ZUPT_VAR];
    pr->zupt_corr = pv[P_ZUPT_CORR];
    pr->scale_var = pv[P_SCALE_VAR];
    pr->stance_vel_var = pv[P_STANCE_VEL_VAR];
    pr->roll_var = pv[P_ROLL_VAR];
    pr->zaru = pv[P_ZARU] != 0.0;
    pr->zaru_var = pv[P_ZARU_VAR];
    pr->max_gap = pv[P_MAX_GAP];
    pr->gate = pv[P_GATE];
    pr->tilt_cos = pv[P_TILT_COS];
    pr->tilt_max_s = pv[P_TILT_MAX_S];
    for (int k = 0; k < NMAX; k++)
        pr->q_rate[k] = k < pr->n ? pv[P_QRATE + k] : 0.0;
    PyBuffer_Release(&pb.view);
    int n = pr->n;
    if (n != 9 && n != 15) {
        PyErr_SetString(PyExc_ValueError, "_kernel.Stream: n_states must be 9 or 15");
        Py_DECREF(S);
        return NULL;
    }
    void *p[10];
    if (stream_buf(S, o[1], 'd', S_LEN, "state", &p[0]) < 0
        || stream_buf(S, o[2], 'd', n * n, "cov", &p[1]) < 0
        || stream_buf(S, o[3], 'd', X_LEN, "misc", &p[2]) < 0
        || stream_buf(S, o[5], 'i', FI_LEN, "fi", &p[4]) < 0
        || stream_buf(S, o[6], 'd', FF_LEN, "ff", &p[5]) < 0) {
        Py_DECREF(S);
        return NULL;
    }
    S->s = p[0];
    S->cov = p[1];
    S->x = p[2];
    S->fi = p[4];
    S->ff = p[5];
    int64_t cap = S->fi[FI_CAP];
    Py_ssize_t w = (Py_ssize_t)S->x[X_W];
    if (w < 1 || cap < S->fi[FI_MAXH] + 2 || S->fi[FI_LOWN] > cap || S->fi[FI_HIGHN] > cap) {
        PyErr_SetString(PyExc_ValueError, "_kernel.Stream: bad window or ring sizes");
        Py_DECREF(S);
        return NULL;
    }
    if (stream_buf(S, o[4], 'd', 6 * w, "terms", &p[3]) < 0
        || stream_buf(S, o[7], 'i', cap, "low_i", &p[6]) < 0
        || stream_buf(S, o[8], 'd', cap, "low_v", &p[7]) < 0
        || stream_buf(S, o[9], 'i', cap, "high_i", &p[8]) < 0
        || stream_buf(S, o[10], 'd', cap, "high_v", &p[9]) < 0) {
        Py_DECREF(S);
        return NULL;
    }
    int64_t wcap = (int64_t)S->x[X_WCAP];
    void *q[5];
    if (wcap < 1 || stream_buf(S, o[14], 'i', 3 * CI_LEN, "ceiling int state", &q[0]) < 0
        || stream_buf(S, o[15], 'd', 3 * CF_LEN + CG_LEN, "ceiling float state", &q[1]) < 0
        || stream_buf(S, o[16], 'd', 3 * 2 * CL_MAX, "levels", &q[2]) < 0
        || stream_buf(S, o[17], 'd', 3 * wcap, "window t", &q[3]) < 0
        || stream_buf(S, o[18], 'd', 3 * wcap, "window rate", &q[4]) < 0) {
        if (wcap < 1)
            PyErr_SetString(PyExc_ValueError, "_kernel.Stream: bad ceiling window size");
        Py_DECREF(S);
        return NULL;
    }
    for (int a = 0; a < 3; a++)
        S->ceil[a] = (ceil_t){(int64_t *)q[0] + a * CI_LEN, (double *)q[1] + a * CF_LEN,
                              (double *)q[2] + a * 2 * CL_MAX, (double *)q[3] + a * wcap,
                              (double *)q[4] + a * wcap};
    S->glob = (double *)q[1] + 3 * CF_LEN;
    S->terms = p[3];
    S->low = (ring_t){(int64_t *)p[6], (double *)p[7], cap, 0, 0};
    S->high = (ring_t){(int64_t *)p[8], (double *)p[9], cap, 0, 0};
    Py_INCREF(o[11]);
    S->gate = o[11];
    Py_INCREF(o[12]);
    S->append = o[12];
    Py_INCREF(o[13]);
    S->t_obj = o[13];
    return (PyObject *)S;
}

/* a 3-vector of floats: a tuple or list of floats, or a 1-d float64 / float32 buffer; 0, or -1
 * (no error set: Python parses it) */
static int vec3(PyObject *v, double *out)
{
    if (PyTuple_CheckExact(v) || PyList_CheckExact(v)) {
        if (PySequence_Fast_GET_SIZE(v) != 3)
            return -1;
        PyObject **it = PySequence_Fast_ITEMS(v);
        for (int j = 0; j < 3; j++) {
            if (PyFloat_Check(it[j])) {
                out[j] = PyFloat_AS_DOUBLE(it[j]);
                continue;
            }
            if (!PyLong_Check(it[j])) /* (what float() takes otherwise: Python's path) */
                return -1;
            out[j] = PyFloat_AsDouble(it[j]); /* float(int) */
            if (out[j] == -1.0 && PyErr_Occurred()) {
                PyErr_Clear();
                return -1;
            }
        }
        return 0;
    }
    if (!PyObject_CheckBuffer(v))
        return -1;
    Py_buffer b;
    if (PyObject_GetBuffer(v, &b, PyBUF_STRIDED_RO | PyBUF_FORMAT) < 0) {
        PyErr_Clear();
        return -1;
    }
    int ok = -1;
    const char *fmt = b.format ? b.format : "B";
    if (fmt[0] == '<' || fmt[0] == '=' || fmt[0] == '@')
        fmt++;
    if (b.ndim == 1 && b.shape[0] == 3 && (fmt[0] == 'd' || fmt[0] == 'f') && fmt[1] == '\0') {
        const char *base = (const char *)b.buf;
        for (int j = 0; j < 3; j++) {
            const char *e = base + j * b.strides[0];
            out[j] = fmt[0] == 'd' ? *(const double *)e : (double)*(const float *)e;
        }
        ok = 0;
    }
    PyBuffer_Release(&b);
    return ok;
}

/* after the gate: detector, filter, gait (see above) */
static int stream_nav(stream_t *S, double t, const double *g, const double *a)
{
    double *s = S->s, *x = S->x;
    double dt = t - s[S_TLAST];
    if (dt > S->pr.max_gap || !(x[X_W] >= 1.0))
        return R_PYTHON; /* a gap: Navigator._step */
    /* StreamingDetector.update: _terms_of_sample into the ring, window sums oldest first */
    double w2 = g[0] * g[0] + g[1] * g[1] + g[2] * g[2];
    double a2 = a[0] * a[0] + a[1] * a[1] + a[2] * a[2];
    double dmag = sqrt(a2) - x[X_G];
    int64_t w = (int64_t)x[X_W], len = (int64_t)x[X_DLEN], head = (int64_t)x[X_DHEAD];
    int64_t slot;
    if (len < w) {
        slot = head + len;
        if (slot >= w)
            slot -= w;
        len++;
    } else {
        slot = head;
        head = head + 1 == w ? 0 : head + 1;
    }
    double *row = S->terms + 6 * slot;
    row[0] = w2;
    row[1] = a2;
    row[2] = a[0];
    row[3] = a[1];
    row[4] = a[2];
    row[5] = dmag * dmag;
    const double *r0 = S->terms + 6 * head;
    double s0 = r0[0], s1 = r0[1], s2 = r0[2], s3 = r0[3], s4 = r0[4], s5 = r0[5];
    for (int64_t j = 1; j < len; j++) {
        int64_t q = head + j;
        if (q >= w)
            q -= w;
        const double *r = S->terms + 6 * q;
        s0 += r[0];
        s1 += r[1];
        s2 += r[2];
        s3 += r[3];
        s4 += r[4];
        s5 += r[5];
    }
    (void)s5;
    x[X_DLEN] = (double)len;
    x[X_DHEAD] = (double)head;
    /* _statistic_from_sums, the shoe form (footfall) */
    double gg = x[X_G], nn = (double)len;
    double s_a_sq = s2 * s2 + s3 * s3 + s4 * s4;
    double norm_sum = sqrt(s_a_sq);
    double acc_term = s1 - 2.0 * gg * norm_sum + nn * (gg * gg);
    double stat = (acc_term * x[X_INVSA2] + s0 * x[X_INVSW2]) / nn;
    x[X_LASTSTAT] = stat;
    int64_t *si = S->fi;
    S->low.head = si[FI_LOWH];
    S->low.len = si[FI_LOWN];
    S->high.head = si[FI_HIGHH];
    S->high.len = si[FI_HIGHN];
    foot_t f;
    foot_load(&f, si, S->ff, &S->low, &S->high);
    int decision = foot_step(&f, si, S->ff, stat, w2);
    foot_store(&f, si, S->ff);
    x[X_DEC] = decision ? 1.0 : 0.0;
    /* Navigator._step */
    filt_t F = {s, S->cov, &S->pr};
    if (nav_row(&F, t, dt, g, a, decision, NULL, S->keep_state, S->keep_cov))
        return R_DECIDED; /* a gated ZUPT: Python books it */
    /* PeakRepair.history */
    int64_t hn = (int64_t)x[X_HN], hh = (int64_t)x[X_HHEAD];
    int64_t hs = hh + hn;
    if (hn < 3) {
        hn++;
    } else {
        hs = hh;
        hh = hh + 1 == 3 ? 0 : hh + 1;
    }
    if (hs >= 3)
        hs -= 3;
    double *h = x + X_HIST + 4 * hs;
    h[0] = t;
    h[1] = g[0];
    h[2] = g[1];
    h[3] = g[2];
    x[X_HN] = (double)hn;
    x[X_HHEAD] = (double)hh;
    /* GaitEstimator.update where it only counts */
    int was = x[X_WAS] != 0.0, end_ok = x[X_ENDT_OK] != 0.0;
    if (decision == was && (decision || !end_ok)) {
        x[X_GSAMP] += 1.0;
        if (decision)
            x[X_GSTANCE] += 1.0;
        return R_DONE;
    }
    if (!decision && !was && end_ok
        && !(x[X_ONSET_OK] != 0.0 && t - x[X_ENDT] >= x[X_MERGE])) {
        x[X_GSAMP] += 1.0;
        return R_DONE;
    }
    return R_GAIT;
}

/* InputGate.check's rejection of a sample for the reason ``key`` (code R_*): counted */
static PyObject *stream_reject(stream_t *S, PyObject *key, int code)
{
    PyObject *rej = PyObject_GetAttr(S->gate, str_rejections);
    if (rej == NULL)
        return NULL;
    PyObject *v = PyDict_Check(rej) ? PyDict_GetItemWithError(rej, key) : NULL; /* borrowed */
    PyObject *one = v ? PyLong_FromLong(1) : NULL;
    PyObject *sum = one ? PyNumber_Add(v, one) : NULL;
    int bad = sum == NULL || PyDict_SetItem(rej, key, sum) < 0;
    Py_XDECREF(one);
    Py_XDECREF(sum);
    Py_DECREF(rej);
    if (bad) {
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_RuntimeError, "Stream.feed: gate.rejections not a dict");
        return NULL;
    }
    return PyLong_FromLong(code);
}

/* InputGate._count_clip(flags, offset) (offset 0: gyro, 3: accelerometer): the flags as the
 * tuple of bools it is given (new reference), or NULL */
static PyObject *stream_count_clip(stream_t *S, const int *flags, long offset)
{
    PyObject *ft = Py_BuildValue("(OOO)", flags[0] ? Py_True : Py_False,
                                 flags[1] ? Py_True : Py_False, flags[2] ? Py_True : Py_False);
    PyObject *off = ft ? PyLong_FromLong(offset) : NULL;
    PyObject *r = off ? PyObject_CallMethodObjArgs(S->gate, str_count_clip, ft, off, NULL) : NULL;
    Py_XDECREF(off);
    if (r == NULL) {
        Py_XDECREF(ft);
        return NULL;
    }
    Py_DECREF(r);
    return ft;
}

static PyObject *stream_feed(stream_t *S, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "Stream.feed(t, gyro, accel)");
        return NULL;
    }
    if (stream_cleared(S))
        return NULL;
    double t, g[3], a[3];
    double *x = S->x;
    if (PyFloat_Check(args[0])) {
        t = PyFloat_AS_DOUBLE(args[0]);
    } else { /* float(t_s) */
        t = PyFloat_AsDouble(args[0]);
        if (t == -1.0 && PyErr_Occurred()) {
            PyErr_Clear();
            return PyLong_FromLong(R_GATE);
        }
    }
    if (vec3(args[1], g) < 0 || vec3(args[2], a) < 0)
        return PyLong_FromLong(R_GATE);
    /* InputGate.check: the common case only */
    if (!(isfinite(t) && isfinite(g[0]) && isfinite(g[1]) && isfinite(g[2]) && isfinite(a[0])
          && isfinite(a[1]) && isfinite(a[2])))
        return stream_reject(S, str_non_finite, R_NON_FINITE);
    /* (before the time rules, which use the clock as the stream left it: X_GT) */
    PyObject *cur = PyObject_GetAttr(S->gate, str_t_last_s);
    if (cur == NULL)
        return NULL;
    Py_DECREF(cur);
    if (cur != S->t_obj)
        return PyLong_FromLong(R_PYTHON); /* the gate's clock was changed elsewhere */
    double d = t - x[X_GT];
    if (d <= 0.0 && d > -x[X_JMIN])
        return stream_reject(S, str_late, R_LATE); /* a duplicate or backward stamp */
    if (!(d > 0.0 && d <= x[X_JMIN]))
        return PyLong_FromLong(R_GATE); /* off the time line: an outlier or a jump */
    for (int j = 0; j < 3; j++)
        if (fabs(g[j]) > x[X_GH] || fabs(a[j]) > x[X_AH])
            return stream_reject(S, str_beyond, R_BEYOND);
    if (x[X_CAND] != 0.0)
        return PyLong_FromLong(R_GATE);
    if (x[X_ACC] + 1.0 >= x[X_BLOCK])
        return PyLong_FromLong(R_GATE); /* InputGate._end_block */
    if (t - S->s[S_TLAST] > S->pr.max_gap)
        return PyLong_FromLong(R_PYTHON);
    /* _admit: the gyro clip flags (the learnt ceilings see the sample), the clock advances */
    double a0 = fabs(g[0]), a1 = fabs(g[1]), a2 = fabs(g[2]), cmin = x[X_CMIN];
    double low = cmin < x[X_GR] ? cmin : x[X_GR], *prev = x + X_PREV;
    int flags[3] = {0, 0, 0}, clipped = 0;
    if (a0 >= low || a1 >= low || a2 >= low || prev[0] != 0.0 || prev[1] != 0.0
        || prev[2] != 0.0) {
        int64_t wcap = (int64_t)x[X_WCAP];
        for (int ax = 0; ax < 3; ax++) {
            ceil_t *c = &S->ceil[ax];
            int64_t head = c->si[CI_WHEAD], len = c->si[CI_WLEN];
            if (len + 1 > wcap)
                return PyLong_FromLong(R_PYTHON); /* a flat stretch longer than the buffers */
            if (head + len + 1 > wcap) {
                memmove(c->wt, c->wt + head, sizeof(double) * len);
                memmove(c->wv, c->wv + head, sizeof(double) * len);
                c->si[CI_WHEAD] = 0;
            }
        }
        clipped = gyro_clip(S->ceil, S->glob, g, prev, t, flags);
        double mx = a0 > a1 ? a0 : a1;
        mx = mx > a2 ? mx : a2;
        if (mx >= cmin) {
            prev[0] = a0;
            prev[1] = a1;
            prev[2] = a2;
        } else {
            prev[0] = prev[1] = prev[2] = 0.0;
        }
    }
    int af[3] = {fabs(a[0]) >= x[X_AR], fabs(a[1]) >= x[X_AR], fabs(a[2]) >= x[X_AR]};
    if (clipped || af[0] || af[1] || af[2]) { /* _count_clip, saturated, last_clip_gyro */
        PyObject *ft = clipped ? stream_count_clip(S, flags, 0) : NULL;
        if (clipped && ft == NULL)
            return NULL;
        PyObject *fa = af[0] || af[1] || af[2] ? stream_count_clip(S, af, 3) : NULL;
        int bad = (af[0] || af[1] || af[2]) && fa == NULL;
        Py_XDECREF(fa);
        PyObject *sat = bad ? NULL : PyObject_GetAttr(S->gate, str_saturated);
        PyObject *one = sat ? PyLong_FromLong(1) : NULL;
        PyObject *sat1 = one ? PyNumber_Add(sat, one) : NULL;
        bad = sat1 == NULL || PyObject_SetAttr(S->gate, str_saturated, sat1) < 0
              || (clipped && PyObject_SetAttr(S->gate, str_last_clip, ft) < 0);
        Py_XDECREF(sat);
        Py_XDECREF(one);
        Py_XDECREF(sat1);
        Py_XDECREF(ft);
        if (bad)
            return NULL;
    }
    PyObject *tf = PyFloat_FromDouble(t);
    PyObject *acc = tf ? PyLong_FromLongLong((long long)x[X_ACC] + 1) : NULL;
    if (acc == NULL || PyObject_SetAttr(S->gate, str_accepted, acc) < 0
        || PyObject_SetAttr(S->gate, str_t_last_s, tf) < 0) {
        Py_XDECREF(tf);
        Py_XDECREF(acc);
        return NULL;
    }
    Py_DECREF(acc);
    PyObject *r = PyObject_CallOneArg(S->append, tf);
    if (r == NULL) {
        Py_DECREF(tf);
        return NULL;
    }
    Py_DECREF(r);
    Py_SETREF(S->t_obj, tf);
    x[X_GT] = t;
    x[X_ACC] += 1.0;
    if (clipped)
        return PyLong_FromLong(R_CLIPPED); /* PeakRepair holds it: Python */
    return PyLong_FromLong(stream_nav(S, t, g, a));
}

static PyObject *stream_navigate(stream_t *S, PyObject *const *args, Py_ssize_t nargs)
{
    double t, g[3], a[3];
    if (nargs != 3 || !PyFloat_Check(args[0]) || vec3(args[1], g) < 0 || vec3(args[2], a) < 0) {
        PyErr_SetString(PyExc_TypeError, "Stream.navigate(t: float, gyro, accel: 3 floats)");
        return NULL;
    }
    if (stream_cleared(S))
        return NULL;
    t = PyFloat_AS_DOUBLE(args[0]);
    return PyLong_FromLong(stream_nav(S, t, g, a));
}

/* set_clock(t_last_s): the gate's clock object after Python checked a sample */
static PyObject *stream_set_clock(stream_t *S, PyObject *obj)
{
    if (stream_cleared(S))
        return NULL;
    Py_INCREF(obj);
    Py_SETREF(S->t_obj, obj);
    Py_RETURN_NONE;
}

/* clock() -> the gate's t_last_s as the stream last saw it */
static PyObject *stream_clock(stream_t *S, PyObject *unused)
{
    (void)unused;
    if (stream_cleared(S))
        return NULL;
    Py_INCREF(S->t_obj);
    return S->t_obj;
}

/* snapshot(direction, context) -> (the navigated samples counted in the state, the instance
 * dict of a `pipeline._StreamState`: t_s, accepted, rejection, aligned, stance, attitude_q,
 * gyro_bias_rad_s, walking_direction_ne (= direction) and _src = (bytearray of the position
 * and velocity, bytearray of the covariance, float64; context)) */
static PyObject *str_t_s, *str_rejection, *str_aligned, *str_stance,
    *str_attitude_q, *str_gyro_bias, *str_direction, *str_src;

static PyObject *stream_snapshot(stream_t *S, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "Stream.snapshot(direction, context)");
        return NULL;
    }
    const double *s = S->s;
    int n = S->pr.n;
    PyObject *d = PyDict_New();
    if (d == NULL)
        return NULL;
    /* position then velocity, and the covariance: bytearrays (numpy views of them are
     * writable arrays of their own, as the Python path's copies) */
    PyObject *pv = PyByteArray_FromStringAndSize(NULL, (Py_ssize_t)sizeof(double) * 6);
    PyObject *cb = pv ? PyByteArray_FromStringAndSize(NULL, (Py_ssize_t)sizeof(double) * n * n)
                      : NULL;
    if (cb == NULL) {
        Py_XDECREF(pv);
        goto fail;
    }
    double *pvd = (double *)PyByteArray_AS_STRING(pv);
    memcpy(pvd, s + S_P, sizeof(double) * 3);
    memcpy(pvd + 3, s + S_V, sizeof(double) * 3);
    memcpy(PyByteArray_AS_STRING(cb), S->cov, sizeof(double) * n * n);
    PyObject *src = PyTuple_Pack(3, pv, cb, args[1]);
    Py_DECREF(pv);
    Py_DECREF(cb);
    if (src == NULL)
        goto fail;
    PyObject *vals[5] = {PyFloat_FromDouble(s[S_TLAST]),
                         Py_BuildValue("(dddd)", s[S_Q], s[S_Q + 1], s[S_Q + 2], s[S_Q + 3]),
                         Py_BuildValue("(ddd)", s[S_BG], s[S_BG + 1], s[S_BG + 2]), src, NULL};
    PyObject *keys[4] = {str_t_s, str_attitude_q, str_gyro_bias, str_src};
    int bad = 0;
    for (int j = 0; j < 4; j++) {
        if (vals[j] == NULL || PyDict_SetItem(d, keys[j], vals[j]) < 0)
            bad = 1;
        Py_XDECREF(vals[j]);
    }
    if (bad || PyDict_SetItem(d, str_accepted, Py_True) < 0
        || PyDict_SetItem(d, str_rejection, Py_None) < 0
        || PyDict_SetItem(d, str_aligned, Py_True) < 0
        || PyDict_SetItem(d, str_stance, s[S_STANCE] != 0.0 ? Py_True : Py_False) < 0
        || PyDict_SetItem(d, str_direction, args[0]) < 0)
        goto fail;
    return Py_BuildValue("(dN)", s[S_STEPS], d);
fail:
    Py_DECREF(d);
    return NULL;
}

/* state_sigmas(pv, cov, t, consts, dir_n, dir_e, k, table, row) -> (par, perp, a_par, a_perp):
 * the sigmas of a `pipeline._StreamState` (Navigator._sigmas) from its snapshot (position and
 * velocity, covariance: float64 bytearrays), its time t, the constants SG_* (float64), the
 * walking direction, the ZUPT rate k and the path bound's accumulators (PathBound's buffer,
 * float64 (F, 8), and the footfall row); NaN as math.nan itself */
static PyObject *nan_obj;

static PyObject *kernel_state_sigmas(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 9 || !PyByteArray_Check(args[0]) || !PyByteArray_Check(args[1])
        || PyByteArray_GET_SIZE(args[0]) != 6 * (Py_ssize_t)sizeof(double)) {
        PyErr_SetString(PyExc_TypeError,
                        "state_sigmas(pv, cov, t, consts, dir_n, dir_e, k, table, row)");
        return NULL;
    }
    double t = PyFloat_AsDouble(args[2]);
    double dn = PyFloat_AsDouble(args[4]), de = PyFloat_AsDouble(args[5]);
    double k = PyFloat_AsDouble(args[6]);
    Py_ssize_t row = PyLong_AsSsize_t(args[8]);
    if (PyErr_Occurred())
        return NULL;
    Py_ssize_t len = PyByteArray_GET_SIZE(args[1]) / (Py_ssize_t)sizeof(double);
    int n = len == 225 ? 15 : (len == 81 ? 9 : 0);
    if (n == 0) {
        PyErr_SetString(PyExc_ValueError, "state_sigmas: not a stream snapshot");
        return NULL;
    }
    const double *pos = (const double *)PyByteArray_AS_STRING(args[0]);
    const double *cov = (const double *)PyByteArray_AS_STRING(args[1]);
    buf_t b[2];
    memset(b, 0, sizeof b);
    PyObject *result = NULL;
    if (get_buf_kind(args[3], &b[0], 0, 'd', SG_LEN, "consts") < 0)
        goto done;
    if (PyObject_GetBuffer(args[7], &b[1].view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0)
        goto done;
    b[1].held = 1;
    if (row < 0 || (row + 1) * 8 > b[1].view.len / 8 || b[1].view.itemsize != 8) {
        PyErr_SetString(PyExc_ValueError, "state_sigmas: footfall row out of range");
        goto done;
    }
    double out[4];
    row_sigma((const double *)b[0].view.buf, t, 1, cov[6 * n + 6], cov[6 * n + 7],
              cov[7 * n + 7], pos, dn, de, k, (const double *)b[1].view.buf + 8 * row, out);
    result = PyTuple_New(4);
    for (int j = 0; result && j < 4; j++) {
        PyObject *v = isnan(out[j]) ? (Py_INCREF(nan_obj), nan_obj) : PyFloat_FromDouble(out[j]);
        if (v == NULL) {
            Py_CLEAR(result);
            break;
        }
        PyTuple_SET_ITEM(result, j, v);
    }
done:
    release_bufs(b, 2);
    return result;
}

/* ------------------------------------------------------------ touchdown strapdown ------ */
/* The touchdown fit's strapdown (clip_repair.PeakRepair._fit): the step lengths and the gap
 * rule of pipeline.Navigator._strapdown_velocities, then ekf.ZuptEkf.strapdown_velocities
 * operation by operation (the nominal part of `propagate`: trapezoid plus coning rotation
 * vector, q <- q exp(r), trapezoid specific force in NED, gravity). The filter state in
 * (SD_*): q (w, x, y, z) of C_bn, NED velocity m/s, gyro bias rad/s, accelerometer bias m/s^2,
 * the last bias-corrected rate rad/s and NED specific force m/s^2, gravity m/s^2. */
enum { SD_Q = 0, SD_V = 4, SD_BG = 7, SD_BA = 10, SD_WPREV = 13, SD_FNPREV = 16, SD_G = 19,
       SD_LEN = 20 };

/* The float value of a Python number (PyFloat_AsDouble; -1 with an exception on failure) */
static inline double as_double(PyObject *o)
{
    return PyFloat_CheckExact(o) ? PyFloat_AS_DOUBLE(o) : PyFloat_AsDouble(o);
}

/* n floats of the sequence obj into out; -1 with an exception if it is not n numbers */
static int read_floats(PyObject *obj, double *out, Py_ssize_t n, const char *what)
{
    PyObject *f = PySequence_Fast(obj, "strapdown: a state or row is not a sequence");
    if (f == NULL)
        return -1;
    if (PySequence_Fast_GET_SIZE(f) != n) {
        Py_DECREF(f);
        PyErr_Format(PyExc_ValueError, "strapdown: %s is not %zd numbers", what, n);
        return -1;
    }
    PyObject **items = PySequence_Fast_ITEMS(f);
    for (Py_ssize_t k = 0; k < n; k++)
        out[k] = as_double(items[k]);
    Py_DECREF(f);
    return PyErr_Occurred() ? -1 : 0;
}

static PyObject *kernel_strapdown(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 8) {
        PyErr_SetString(PyExc_TypeError,
                        "strapdown(state, t_last, max_gap, t, gyros, accels, first, last)");
        return NULL;
    }
    double st[SD_LEN];
    if (read_floats(args[0], st, SD_LEN, "state") < 0)
        return NULL;
    const double t_last = as_double(args[1]), max_gap = as_double(args[2]);
    const Py_ssize_t first = PyLong_AsSsize_t(args[6]), last = PyLong_AsSsize_t(args[7]);
    if (PyErr_Occurred())
        return NULL;
    PyObject *tf = NULL, *gf = NULL, *af = NULL, *result = NULL;
    double *dts = NULL;
    tf = PySequence_Fast(args[3], "strapdown: t is not a sequence");
    gf = tf ? PySequence_Fast(args[4], "strapdown: gyros is not a sequence") : NULL;
    af = gf ? PySequence_Fast(args[5], "strapdown: accels is not a sequence") : NULL;
    if (af == NULL)
        goto done;
    const Py_ssize_t n = PySequence_Fast_GET_SIZE(tf);
    if (n == 0 || last >= n || last >= PySequence_Fast_GET_SIZE(gf)
        || last >= PySequence_Fast_GET_SIZE(af)) {
        PyErr_SetString(PyExc_IndexError, "strapdown: fewer rows than last + 1");
        goto done;
    }
    dts = PyMem_Malloc((size_t)n * sizeof(double));
    if (dts == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    PyObject **ts = PySequence_Fast_ITEMS(tf);
    double prev = t_last;
    for (Py_ssize_t i = 0; i < n; i++) {
        const double ti = as_double(ts[i]);
        dts[i] = ti - prev;
        prev = ti;
    }
    if (PyErr_Occurred())
        goto done;
    for (Py_ssize_t i = 0; i < n; i++)
        if (!(0.0 < dts[i] && dts[i] <= max_gap)) { /* a gap (or NaN): no velocities */
            result = Py_None;
            Py_INCREF(result);
            goto done;
        }
    const Py_ssize_t from = first < 0 ? 0 : first;
    result = PyList_New(last >= from ? 3 * (last - from + 1) : 0);
    if (result == NULL)
        goto done;
    double q[4] = {st[SD_Q], st[SD_Q + 1], st[SD_Q + 2], st[SD_Q + 3]};
    const double *bg = st + SD_BG, *ba = st + SD_BA, g = st[SD_G];
    double pwx = st[SD_WPREV], pwy = st[SD_WPREV + 1], pwz = st[SD_WPREV + 2];
    double pf[3] = {st[SD_FNPREV], st[SD_FNPREV + 1], st[SD_FNPREV + 2]};
    double vx = st[SD_V], vy = st[SD_V + 1], vz = st[SD_V + 2];
    PyObject **gyros = PySequence_Fast_ITEMS(gf), **accels = PySequence_Fast_ITEMS(af);
    for (Py_ssize_t i = 0; i <= last; i++) {
        double gy[3], ac[3], fn[3];
        if (read_floats(gyros[i], gy, 3, "a gyro row") < 0
            || read_floats(accels[i], ac, 3, "an accel row") < 0) {
            Py_CLEAR(result);
            goto done;
        }
        const double dt = dts[i];
        const double wx = gy[0] - bg[0], wy = gy[1] - bg[1], wz = gy[2] - bg[2];
        const double h = 0.5 * dt;
        const double c = dt * dt / 12.0;
        rotated_quaternion(q, (pwx + wx) * h + c * (pwy * wz - pwz * wy),
                           (pwy + wy) * h + c * (pwz * wx - pwx * wz),
                           (pwz + wz) * h + c * (pwx * wy - pwy * wx), 0);
        rotate(q, ac[0] - ba[0], ac[1] - ba[1], ac[2] - ba[2], fn);
        vx += (pf[0] + fn[0]) * h;
        vy += (pf[1] + fn[1]) * h;
        vz += ((pf[2] + fn[2]) * 0.5 + g) * dt;
        pwx = wx;
        pwy = wy;
        pwz = wz;
        pf[0] = fn[0];
        pf[1] = fn[1];
        pf[2] = fn[2];
        if (i >= from) {
            const double v3[3] = {vx, vy, vz};
            for (int k = 0; k < 3; k++) {
                PyObject *o = PyFloat_FromDouble(v3[k]);
                if (o == NULL) {
                    Py_CLEAR(result);
                    goto done;
                }
                PyList_SET_ITEM(result, 3 * (i - from) + k, o);
            }
        }
    }
done:
    PyMem_Free(dts);
    Py_XDECREF(tf);
    Py_XDECREF(gf);
    Py_XDECREF(af);
    return result;
}

static PyMethodDef stream_methods[] = {
    {"snapshot", (PyCFunction)(void (*)(void))stream_snapshot, METH_FASTCALL,
     "snapshot(direction, context) -> (steps, the instance dict of a _StreamState)"},
    {"feed", (PyCFunction)(void (*)(void))stream_feed, METH_FASTCALL,
     "feed(t, gyro, accel) -> 0 done, 1 Python takes the sample, 2 done but the gait update is "
     "Python's, 3 the gate's rules are Python's (nothing done), 5 a gated ZUPT after the "
     "detector."},
    {"navigate", (PyCFunction)(void (*)(void))stream_navigate, METH_FASTCALL,
     "navigate(t, gyro, accel): feed after the gate (Python checked the sample)."},
    {"set_clock", (PyCFunction)stream_set_clock, METH_O, "set_clock(gate.t_last_s)"},
    {"clock", (PyCFunction)stream_clock, METH_NOARGS, "clock() -> gate.t_last_s last seen"},
    {NULL, NULL, 0, NULL}};

static PyTypeObject StreamType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "zupt_ros.core._kernel.Stream",
    .tp_basicsize = sizeof(stream_t),
    .tp_dealloc = (destructor)stream_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC,
    .tp_traverse = (traverseproc)stream_traverse,
    .tp_clear = (inquiry)stream_clear,
    .tp_free = PyObject_GC_Del,
    .tp_doc = "The per-sample state of Navigator.feed's compiled path (see kernel.py).",
    .tp_methods = stream_methods,
    .tp_new = stream_new,
};

static PyMethodDef kernel_methods[] = {
    {"run", kernel_run, METH_VARARGS,
     "run(state, cov, params, t, gyro, accel, ok, stance, clip, start, stop, out_pos, out_vel, "
     "out_q, out_bg, out_acov, out_vcov, out_pcov, out_cov[, stance_velocity]) -> the first "
     "row not processed.\n"
     "Navigates rows start..stop-1 until a clipped accepted row, a gap or a gated ZUPT (see "
     "kernel.py)."},
    {"footfall", kernel_footfall, METH_VARARGS,
     "footfall(int_state, float_state, low_i, low_v, high_i, high_v, stats, w2s, out): the "
     "footfall detector's stance decisions (see kernel.py)."},
    {"sigmas", kernel_sigmas, METH_VARARGS,
     "sigmas(consts, t, aligned, pcov, pos, row, dirs, rates, foot, table, par, perp, a_par, "
     "a_perp, direction): the filter and analytic sigmas of every row (see kernel.py)."},
    {"state_sigmas", (PyCFunction)(void (*)(void))kernel_state_sigmas, METH_FASTCALL,
     "state_sigmas(pv, cov, t, consts, dir_n, dir_e, k, table, row): the sigmas of a stream "
     "snapshot (see kernel.py)."},
    {"strapdown", (PyCFunction)(void (*)(void))kernel_strapdown, METH_FASTCALL,
     "strapdown(state, t_last, max_gap, t, gyros, accels, first, last) -> the NED velocities "
     "of the rows first..last (a flat list) or None across a gap (see kernel.py)."},
    {"ceilings", kernel_ceilings, METH_VARARGS,
     "ceilings(int_state, float_state, levels, window_t, window_rate, cap, gyro, t, prev, out): "
     "the gyro clip flags of accepted samples with the learnt ceilings (see kernel.py)."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef kernel_module = {PyModuleDef_HEAD_INIT, "_kernel",
                                           "The compiled filter loop of zupt_ros (kernel.py).",
                                           -1, kernel_methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__kernel(void)
{
    PyObject *m = PyModule_Create(&kernel_module);
    if (m == NULL)
        return NULL;
    if (PyModule_AddIntConstant(m, "STATE_LEN", S_LEN) < 0
        || PyModule_AddIntConstant(m, "PARAMS_LEN", P_LEN) < 0
        || PyModule_AddIntConstant(m, "FOOTFALL_INT_LEN", FI_LEN) < 0
        || PyModule_AddIntConstant(m, "FOOTFALL_FLOAT_LEN", FF_LEN) < 0
        || PyModule_AddIntConstant(m, "CEILING_INT_LEN", CI_LEN) < 0
        || PyModule_AddIntConstant(m, "CEILING_FLOAT_LEN", CF_LEN) < 0
        || PyModule_AddIntConstant(m, "CEILING_GLOBAL_LEN", CG_LEN) < 0
        || PyModule_AddIntConstant(m, "CEILING_FLAT_MIN_SAMPLES", FLAT_MIN_SAMPLES) < 0
        || PyModule_AddIntConstant(m, "CEILING_TOPS", CEILING_TOPS) < 0
        || PyModule_AddIntConstant(m, "SIGMAS_LEN", SG_LEN) < 0
        || PyModule_AddIntConstant(m, "STREAM_MISC_LEN", X_LEN) < 0
        || PyModule_AddIntConstant(m, "STRAPDOWN_STATE_LEN", SD_LEN) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    PyObject *math = PyImport_ImportModule("math");
    nan_obj = math ? PyObject_GetAttrString(math, "nan") : NULL;
    Py_XDECREF(math);
    static const struct { PyObject **var; const char *text; } interned[] = {
        {&str_accepted, "accepted"}, {&str_t_last_s, "t_last_s"}, {&str_t_s, "t_s"},
        {&str_saturated, "saturated"}, {&str_last_clip, "last_clip_gyro"},
        {&str_count_clip, "_count_clip"}, {&str_rejections, "rejections"},
        {&str_non_finite, "non_finite"}, {&str_late, "time_not_increasing"},
        {&str_beyond, "beyond_hard_limit"}, {&str_rejection, "rejection"},
        {&str_aligned, "aligned"}, {&str_stance, "stance"}, {&str_attitude_q, "attitude_q"},
        {&str_gyro_bias, "gyro_bias_rad_s"}, {&str_direction, "walking_direction_ne"},
        {&str_src, "_src"}};
    int failed = nan_obj == NULL;
    for (size_t i = 0; !failed && i < sizeof interned / sizeof interned[0]; i++)
        failed = (*interned[i].var = PyUnicode_InternFromString(interned[i].text)) == NULL;
    if (failed || PyType_Ready(&StreamType) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    Py_INCREF(&StreamType);
    if (PyModule_AddObject(m, "Stream", (PyObject *)&StreamType) < 0) {
        Py_DECREF(&StreamType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
