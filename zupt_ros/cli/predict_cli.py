"""zupt_predict: position error of a ZUPT-aided foot-mounted IMU before buying or mounting it.

Forward: given the IMU noise (ARW, VRW), sample rate, ZUPT sigma and gait, print sigma_par,
sigma_perp and CEP50 at a time from the paper's eqs. (11)/(12) (Wang et al. 2018, as published,
s_N read as mean speed) and from the exact covariance predictor of the same 9-state EKF model,
with the validity flags of the closed form.

Inverse (--inverse --cep50-m X --time-s T): the largest gyro ARW (deg/sqrt(h)) whose CEP50 at T
stays <= X, from both.

Datasheet units on the command line (deg/sqrt(h), mg/sqrt(Hz), deg); SI inside. The walk is a
straight line north, so "parallel" = north and "perpendicular" = east.
Exit status: 0 success, 1 inverse question without a solution, 2 bad input.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from zupt_ros.core import analytic
from zupt_ros.core.sim import GaitSpec
from zupt_ros.core.units import (
    arw_deg_per_sqrt_h_to_rad_per_sqrt_s,
    deg_to_rad,
    vrw_mg_per_sqrt_hz_to_m_s_per_sqrt_s,
)

PROG = "zupt_predict"

# Physical ranges accepted on the command line: (low, high, low_inclusive).
RANGES = {
    "arw_deg_rt_h": (0.0, 1000.0, False),
    "vrw_mg_rt_hz": (0.0, 100.0, True),
    "rate_hz": (1.0, 10000.0, True),
    "zupt_sigma_mps": (0.0, 10.0, False),
    "stride_period_s": (0.0, 10.0, False),
    "stance_s": (0.0, 10.0, False),
    "stride_length_m": (0.0, 10.0, False),
    "time_s": (0.0, 1e5, False),
    "initial_heading_sigma_deg": (0.0, 180.0, True),
    "cep50_m": (0.0, 1e6, False),
}
MAX_SAMPLES_PER_STRIDE = 20000
INVERSE_ARW_BRACKET_DEG_RT_H = (1e-5, 1000.0)


class InputError(Exception):
    """Bad command-line input (reported on one line, exit status 2)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line on stderr, exit 2 (argparse prints usage too)
        raise InputError(message)


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface (defaults: the paper's Fig. 2 setup, walk at 1.25 m/s)."""
    p = _Parser(prog=PROG, description=__doc__.split("\n\n")[0])
    a = p.add_argument
    a("--arw-deg-rt-h", type=_number, default=None,
      help="gyro angle random walk, deg/sqrt(h) (required unless --inverse)")
    a("--vrw-mg-rt-hz", type=_number, default=0.14,
      help="accelerometer velocity random walk, mg/sqrt(Hz) (default 0.14)")
    a("--rate-hz", type=_number, default=100.0, help="IMU sample rate, Hz (default 100)")
    a("--zupt-sigma-mps", type=_number, default=0.01,
      help="ZUPT velocity measurement sigma w, m/s (default 0.01)")
    a("--stride-period-s", type=_number, default=1.12,
      help="gait cycle of the instrumented foot, s (default 1.12)")
    a("--stance-s", type=_number, default=0.44,
      help="zero-velocity (stance) time per cycle, s (default 0.44)")
    a("--stride-length-m", type=_number, default=1.4,
      help="distance between footfalls of the same foot, m (default 1.4)")
    a("--time-s", type=_number, default=107.0, help="walking time, s (default 107)")
    a("--initial-heading-sigma-deg", type=_number, default=0.0,
      help="initial heading sigma, deg (default 0 = eq. 12 as published)")
    a("--json", action="store_true", help="print one JSON object instead of text")
    a("--plot", metavar="FILE.png", default=None,
      help="also write sigma vs time (log-log) to this PNG")
    a("--inverse", action="store_true",
      help="answer the largest ARW with CEP50 <= --cep50-m at --time-s")
    a("--cep50-m", type=_number, default=None, help="CEP50 target for --inverse, m")
    return p


def _check_range(name: str, value: float) -> float:
    lo, hi, lo_inclusive = RANGES[name]
    flag = "--" + name.replace("_", "-")
    if not math.isfinite(value):
        raise InputError(f"{flag} must be a finite number, got {value}")
    ok_lo = value >= lo if lo_inclusive else value > lo
    if not ok_lo or value > hi:
        bracket = "[" if lo_inclusive else "("
        raise InputError(f"{flag} = {value:g} is outside the physical range {bracket}{lo:g}, "
                         f"{hi:g}]")
    return value


def validate(args) -> None:
    """Check every input against `RANGES` and the gait constraints (InputError on failure)."""
    for name in RANGES:
        value = getattr(args, name)
        if value is not None:
            _check_range(name, value)
    if args.inverse:
        if args.cep50_m is None:
            raise InputError("--inverse needs --cep50-m")
        if args.arw_deg_rt_h is not None:
            raise InputError("--arw-deg-rt-h is the unknown of --inverse; do not give it")
    else:
        if args.arw_deg_rt_h is None:
            raise InputError("--arw-deg-rt-h is required (or use --inverse)")
        if args.cep50_m is not None:
            raise InputError("--cep50-m is only used with --inverse")
    if not args.stance_s < args.stride_period_s:
        raise InputError(f"--stance-s ({args.stance_s:g}) must be shorter than "
                         f"--stride-period-s ({args.stride_period_s:g})")
    if args.stance_s * args.rate_hz < 1.0:
        raise InputError("--stance-s x --rate-hz < 1: no ZUPT sample per stance")
    if (args.stride_period_s - args.stance_s) * args.rate_hz < 1.0:
        raise InputError("swing (stride period - stance) x --rate-hz < 1: no swing sample")
    if args.stride_period_s * args.rate_hz > MAX_SAMPLES_PER_STRIDE:
        raise InputError(f"--stride-period-s x --rate-hz > {MAX_SAMPLES_PER_STRIDE} samples per "
                         "stride: too many for the exact predictor")
    if args.time_s < args.stride_period_s:
        raise InputError("--time-s must cover at least one stride period")


class Model:
    """The inputs in SI and both predictions (closed form and exact) as functions of ARW."""

    def __init__(self, args):
        self.args = args
        self.gait = GaitSpec(stride_period_s=args.stride_period_s, stance_s=args.stance_s,
                             stride_length_m=args.stride_length_m)
        self.speed_mps = self.gait.mean_speed_mps
        self.vrw = vrw_mg_per_sqrt_hz_to_m_s_per_sqrt_s(args.vrw_mg_rt_hz)
        self.psi0_rad = deg_to_rad(args.initial_heading_sigma_deg)
        self.profile = analytic.gait_profile(self.gait, args.rate_hz,
                                             max_samples=MAX_SAMPLES_PER_STRIDE)

    def bounds(self, arw_deg_rt_h: float, time_s=None, with_cep=True):
        a = self.args
        return analytic.analytic_bounds(
            a.time_s if time_s is None else time_s, stride_period_s=a.stride_period_s,
            stance_s=a.stance_s, rate_hz=a.rate_hz, zupt_sigma_mps=a.zupt_sigma_mps,
            arw_rad_per_sqrt_s=arw_deg_per_sqrt_h_to_rad_per_sqrt_s(arw_deg_rt_h),
            mean_speed_mps=self.speed_mps, vrw_m_s_per_sqrt_s=self.vrw,
            initial_heading_sigma_rad=self.psi0_rad, with_cep=with_cep)

    def predictor(self, arw_deg_rt_h: float) -> analytic.ExactPredictor:
        f_nav, stance = self.profile
        return analytic.ExactPredictor(f_nav, stance, self.args.rate_hz,
                                       arw_deg_per_sqrt_h_to_rad_per_sqrt_s(arw_deg_rt_h),
                                       self.vrw, self.args.zupt_sigma_mps)

    def exact(self, arw_deg_rt_h: float, per_sample=False):
        return self.predictor(arw_deg_rt_h).predict(
            self.args.time_s, initial_heading_sigma_rad=self.psi0_rad, per_sample=per_sample)

    def exact_sigmas(self, arw_deg_rt_h: float):
        out = self.exact(arw_deg_rt_h)
        par, perp = out.final_sigma_parallel_m, out.final_sigma_perpendicular_m
        return par, perp, analytic.cep50_m(par, perp)

    def formula_cep(self, arw_deg_rt_h: float) -> float:
        return self.bounds(arw_deg_rt_h).cep50_m

    def exact_cep(self, arw_deg_rt_h: float) -> float:
        return self.exact_sigmas(arw_deg_rt_h)[2]


def _inputs_dict(args) -> dict:
    return {name: getattr(args, name) for name in (
        "arw_deg_rt_h", "vrw_mg_rt_hz", "rate_hz", "zupt_sigma_mps", "stride_period_s",
        "stance_s", "stride_length_m", "time_s", "initial_heading_sigma_deg")}


def _flags_dict(b) -> dict:
    return {"vrw_ratio": b.vrw_ratio, "vrw_flag": bool(b.vrw_flag),
            "high_arw_ratio": b.high_arw_ratio, "high_arw_flag": bool(b.high_arw_flag)}


def forward(model: Model) -> tuple[dict, int]:
    args = model.args
    b = model.bounds(args.arw_deg_rt_h)
    par, perp, cep = model.exact_sigmas(args.arw_deg_rt_h)
    arw_rad = arw_deg_per_sqrt_h_to_rad_per_sqrt_s(args.arw_deg_rt_h)
    result = {
        "inputs": _inputs_dict(args),
        "mean_speed_mps": model.speed_mps,
        "sigma_parallel_m": b.sigma_parallel_m,
        "sigma_perpendicular_m": b.sigma_perpendicular_m,
        "cep50_m": b.cep50_m,
        "paper_semi_axes_m": list(b.paper_semi_axes_m),
        "terms_m2": {"zupt": b.zupt_variance_m2,
                     "heading_random_walk": b.heading_random_walk_variance_m2,
                     "initial_heading": b.initial_heading_variance_m2},
        "crossover_time_s": analytic.crossover_time_s(
            args.stride_period_s, args.stance_s, args.rate_hz, args.zupt_sigma_mps, arw_rad,
            model.speed_mps),
        "exact": {"sigma_parallel_m": par, "sigma_perpendicular_m": perp, "cep50_m": cep},
        "flags": _flags_dict(b),
    }
    return result, 0


def _solve_max_arw(cep_of_arw, target_m):
    """Largest ARW (deg/sqrt(h)) in the bracket with cep_of_arw(ARW) <= target (brentq, log ARW).

    The upper end is found by decades from the lower one, so the exact predictor is only
    evaluated near the answer. Returns (arw or None, cep at the lowest ARW in m, status) with
    status 'ok', 'impossible' (even a near-perfect gyro misses the target) or 'unbounded'.
    """
    from scipy.optimize import brentq

    lo, top = INVERSE_ARW_BRACKET_DEG_RT_H
    floor = cep_of_arw(lo)
    if floor > target_m:
        return None, floor, "impossible"
    hi = lo
    while True:
        hi = min(hi * 10.0, top)
        if cep_of_arw(hi) > target_m:
            break
        if hi >= top:
            return top, floor, "unbounded"
        lo = hi
    log_arw = brentq(lambda x: cep_of_arw(math.exp(x)) - target_m, math.log(lo), math.log(hi),
                     xtol=1e-7, rtol=1e-10)
    return math.exp(log_arw), floor, "ok"


def inverse(model: Model) -> tuple[dict, int]:
    args = model.args
    result = {"inverse": True, "inputs": _inputs_dict(args), "cep50_target_m": args.cep50_m,
              "time_s": args.time_s}
    code = 0
    for key, fn in (("formula", model.formula_cep), ("exact", model.exact_cep)):
        arw, floor, status = _solve_max_arw(fn, args.cep50_m)
        entry = {"max_arw_deg_rt_h": arw, "status": status, "cep50_at_zero_arw_m": floor}
        if status == "impossible":
            code = 1
            entry["reason"] = (f"CEP50 is already {floor:.4g} m > {args.cep50_m:g} m with a "
                               "perfect gyro: the along-track (ZUPT) term alone exceeds the "
                               "target")
        else:
            entry["flags"] = _flags_dict(model.bounds(arw))
        if key == "formula":
            result.update({"max_arw_deg_rt_h": arw, "status": status,
                           "cep50_at_zero_arw_m": floor})
            if "reason" in entry:
                result["reason"] = entry["reason"]
            if "flags" in entry:
                result["flags"] = entry["flags"]
        else:
            result["exact"] = entry
    return result, code


def _flag_text(b) -> str:
    vrw = (f"VRW ratio {b.vrw_ratio:.3g} "
           + ("(FLAG > 0.1: VRW not negligible, eqs. 11-12 less reliable)" if b.vrw_flag
              else "(ok)"))
    arw = (f"high-ARW ratio {b.high_arw_ratio:.3g} "
           + ("(FLAG > 0.1: velocity variance at stance not << w^2)" if b.high_arw_flag
              else "(ok)"))
    return f"validity: {vrw}; {arw}"


def format_forward(model: Model, r: dict) -> str:
    a = model.args
    b = model.bounds(a.arw_deg_rt_h)
    e = r["exact"]
    lines = [
        f"{PROG}: straight walk north for {a.time_s:g} s at {model.speed_mps:.3g} m/s "
        f"(stride {a.stride_length_m:g} m / {a.stride_period_s:g} s, stance {a.stance_s:g} s), "
        f"{a.rate_hz:g} Hz, w = {a.zupt_sigma_mps:g} m/s",
        f"IMU: ARW {a.arw_deg_rt_h:g} deg/sqrt(h), VRW {a.vrw_mg_rt_hz:g} mg/sqrt(Hz); "
        f"initial heading sigma {a.initial_heading_sigma_deg:g} deg",
        f"{'':24s}{'sigma_par [m]':>15s}{'sigma_perp [m]':>16s}{'CEP50 [m]':>12s}",
        f"{'eq. (11)/(12)':24s}{r['sigma_parallel_m']:15.4g}{r['sigma_perpendicular_m']:16.4g}"
        f"{r['cep50_m']:12.4g}",
        f"{'exact predictor':24s}{e['sigma_parallel_m']:15.4g}{e['sigma_perpendicular_m']:16.4g}"
        f"{e['cep50_m']:12.4g}",
        f"paper's CEP semi-axes (sigma / 1.2): {r['paper_semi_axes_m'][0]:.4g} m x "
        f"{r['paper_semi_axes_m'][1]:.4g} m",
        f"sigma_perp ~ t^1/2 before, t^3/2 after t = {r['crossover_time_s']:.3g} s",
        _flag_text(b),
    ]
    return "\n".join(lines)


def format_inverse(r: dict) -> str:
    lines = [f"{PROG}: largest gyro ARW with CEP50 <= {r['cep50_target_m']:g} m after "
             f"{r['time_s']:g} s"]
    entries = (("eq. (11)/(12)", {k: r.get(k) for k in ("max_arw_deg_rt_h", "status", "reason",
                                                        "flags")}),
               ("exact predictor", r["exact"]))
    for label, entry in entries:
        status = entry["status"]
        if status == "impossible":
            lines.append(f"{label:16s}: impossible: {entry['reason']}")
        elif status == "unbounded":
            lines.append(f"{label:16s}: any ARW up to {entry['max_arw_deg_rt_h']:g} deg/sqrt(h)")
        else:
            flags = entry["flags"]
            note = " (high-ARW flag: closed form less reliable)" if flags["high_arw_flag"] else ""
            lines.append(f"{label:16s}: {entry['max_arw_deg_rt_h']:.4g} deg/sqrt(h){note}")
    return "\n".join(lines)


def write_plot(model: Model, path: str) -> None:
    """sigma_par, sigma_perp vs time (log-log): eqs. (11)/(12), exact predictor, t^1/2, t^3/2."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    a = model.args
    out = model.exact(a.arw_deg_rt_h)
    keep = out.t_s >= a.stride_period_s
    t_ex = out.t_s[keep]
    t = np.geomspace(a.stride_period_s, a.time_s, 200)
    b = model.bounds(a.arw_deg_rt_h, time_s=t, with_cep=False)
    arw_rad = arw_deg_per_sqrt_h_to_rad_per_sqrt_s(a.arw_deg_rt_h)
    t_c = analytic.crossover_time_s(a.stride_period_s, a.stance_s, a.rate_hz, a.zupt_sigma_mps,
                                    arw_rad, model.speed_mps)
    fig, ax = plt.subplots(figsize=(7.0, 4.8))
    ax.loglog(t, b.sigma_parallel_m, "r--", label="eq. (11) sigma_par")
    ax.loglog(t, b.sigma_perpendicular_m, "m--", label="eq. (12) sigma_perp")
    ax.loglog(t_ex, out.sigma_parallel_m[keep], "b-", label="exact predictor, along track")
    ax.loglog(t_ex, out.sigma_perpendicular_m[keep], "c-", label="exact predictor, cross track")
    # Reference slopes, drawn at half the size of the terms they follow so they stay visible.
    ax.loglog(t, 0.5 * np.sqrt(b.zupt_variance_m2), ":", color="0.4", lw=1.2,
              label="slope t^1/2 (ZUPT term)")
    ax.loglog(t, 0.5 * np.sqrt(b.heading_random_walk_variance_m2), "-.", color="0.4", lw=1.2,
              label="slope t^3/2 (heading term)")
    if a.stride_period_s < t_c < a.time_s:
        ax.axvspan(a.stride_period_s, t_c, color="tab:green", alpha=0.06)
        ax.axvspan(t_c, a.time_s, color="tab:orange", alpha=0.06)
        ax.axvline(t_c, color="0.6", lw=1)
        y_top = ax.get_ylim()[1]
        ax.text(math.sqrt(a.stride_period_s * t_c), y_top, "t^1/2 regime", ha="center",
                va="top", fontsize=8)
        ax.text(math.sqrt(t_c * a.time_s), y_top, "t^3/2 regime", ha="center", va="top",
                fontsize=8)
        ax.text(t_c, ax.get_ylim()[0], f" crossover {t_c:.3g} s", fontsize=8, va="bottom")
    ax.set_xlabel("walking time [s]")
    ax.set_ylabel("position sigma [m]")
    ax.set_title(f"ARW {a.arw_deg_rt_h:g} deg/sqrt(h), VRW {a.vrw_mg_rt_hz:g} mg/sqrt(Hz), "
                 f"{a.rate_hz:g} Hz, w = {a.zupt_sigma_mps:g} m/s", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=110)
    finally:
        plt.close(fig)


def main(argv=None) -> int:
    """Console entry point `zupt_predict` (see the module docstring). Returns the exit status."""
    try:
        args = build_parser().parse_args(argv)
        validate(args)
        if args.plot is not None and args.inverse:
            raise InputError("--plot is for the forward question (not with --inverse)")
        model = Model(args)
        result, code = inverse(model) if args.inverse else forward(model)
        if args.plot is not None:
            try:
                write_plot(model, args.plot)
            except OSError as exc:
                raise InputError(f"cannot write plot {args.plot!r}: {exc.strerror or exc}") \
                    from None
            result["plot"] = args.plot
    except (InputError, ValueError, FloatingPointError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result, indent=2, sort_keys=True))
    else:
        print(format_inverse(result) if args.inverse else format_forward(model, result))
        if "plot" in result:
            print(f"plot written to {result['plot']}")
    return code


if __name__ == "__main__":
    sys.exit(main())
