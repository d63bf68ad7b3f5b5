"""Does one default configuration survive another sample rate and worse stamps?

The SAME motion, sampled differently: every recording with truth of `datasets.DATASETS` is
navigated with `NavConfig()` (no per-variant tuning) through the accuracy bench's own path
(`accuracy_real_walks.evaluate`: CSV -> bag -> `replay_bag`, its fits and containment tests),
once per variant of its samples:

- ``native``: as recorded;
- ``avgK``: decimated by the integer factor K to about 100 Hz (``avg100``) or 200 Hz
  (``avg200``, x-io and OpenShoe only) by averaging each block of K samples, what an IMU's
  output filter does; stamped at the block's mean time (no filter delay, so the truth's time
  base still applies). A clipped flat top averaged with its neighbours lies below the range,
  so the clip detector sees a rounded top: hence also
- ``pickK``: every K-th sample (no anti-alias filter; clipped tops stay flat);
- ``jitter20``: native samples, stamps moved by a uniform +-20 % of the period (sample 0 kept);
- ``ms_dup``: native samples, stamps floored to 1 ms (a host clock in ms) and 0.5 % of the
  messages delivered twice (same stamp and values; the gate rejects the repeat, counted);
- ``burst``: native samples delivered in packets of 10 ms (a driver that reads its serial / USB
  buffer at 100 Hz and stamps on arrival; max(2, round(rate x 10 ms)) samples: 2 at 60 and
  200 Hz, 4 at 400 Hz, 8 at 820 Hz): a packet's samples get the true time of its last sample
  plus 1 us steps, so the steps read ~0, ..., 0, one packet while the sensor sampled
  uniformly (the sum of the steps keeps the total time right, each step is off).

Stamp variants (``jitter20``, ``ms_dup``, ``burst``) run ``--stamp-seeds`` times (different
draws; ``burst`` differs only by its packet phase), the class table pools them. Not run by
default: ``burst_retimed`` / ``native_retimed``, the burst's or the recording's own stamps
re-timed by `retime` (a causal sensor clock: an experiment for a re-timing rule).

UMN (60 Hz) is below 100 Hz: native and the stamp variants only. Per recording and variant it
prints the rate, strides detected (and for foot-prints, the share of surveyed footsteps with a
stance within 0.2 s), RMSE after the whole-track rigid fit (loops: horizontal closure),
containment (whole fit, start fit, consistency fit), the median Mahalanobis d (whole fit) and
NEES per dof after the consistency fit (mean d^2 / 2: 1 for a consistent covariance), and the
input gate's rejections and the navigator's gaps / re-alignments (replay summary.json).

    PYTHONPATH=. python bench/rate_robustness.py [--data DIR] [--out DIR] [--only k1,k2]
        [--variants native,avg100,...] [--set section.key=value]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import accuracy_real_walks as acc  # noqa: E402

from zupt_ros import ConfigError  # noqa: E402
from zupt_ros.core.config import NavConfig  # noqa: E402
from zupt_ros.io import datasets  # noqa: E402

DEFAULT_OUT = Path("/tmp/rate_robustness")
VARIANTS = ("native", "avg100", "pick100", "avg200", "pick200", "jitter20", "ms_dup", "burst",
            "burst_retimed", "native_retimed")
DEFAULT_VARIANTS = VARIANTS[:8]
STAMP_VARIANTS = ("jitter20", "ms_dup", "burst", "burst_retimed")
BURST_S = 0.01  # packet period of the burst variant, s
JITTER_FRACTION = 0.2  # of the sample period, uniform +-
STAMP_QUANTUM_S = 1e-3
DUPLICATE_FRACTION = 0.005
SEED = 20261218


def _is_jitter(variant: str) -> bool:
    """``jitterN``: +-N % of the period (e.g. jitter0.1, a noise floor for the others)."""
    try:
        return variant.startswith("jitter") and 0.0 <= float(variant[6:]) < 50.0
    except ValueError:
        return False


def _order(variant: str) -> int:
    return VARIANTS.index(variant) if variant in VARIANTS else len(VARIANTS)


def factor(rate_hz: float, target_hz: float) -> int:
    """Integer decimation factor taking ``rate_hz`` to about ``target_hz`` (0: none; the
    recording is not above the target)."""
    k = int(round(rate_hz / target_hz))
    return k if k >= 2 else 0


def decimate(rec, k: int, average: bool):
    """(t_s, gyro, accel) at 1/k of the rate: block means (stamp: the block's mean time) or
    every k-th sample."""
    if not average:
        return rec.t_s[::k], rec.gyro_rad_s[::k], rec.accel_m_s2[::k]
    n = (rec.t_s.size // k) * k

    def blocks(a):
        return a[:n].reshape(n // k, k, *a.shape[1:]).mean(axis=1)

    return blocks(rec.t_s), blocks(rec.gyro_rad_s), blocks(rec.accel_m_s2)


def jitter(rec, seed: int, fraction: float = JITTER_FRACTION):
    """Native samples with stamps moved by U(-f, f) periods, f = ``fraction`` (< 0.5: the
    order is kept); sample 0 unmoved (stamps stay >= 0)."""
    rng = np.random.default_rng(seed)
    dt = 1.0 / rec.rate_hz
    t = rec.t_s + rng.uniform(-fraction, fraction, rec.t_s.size) * dt
    t[0] = rec.t_s[0]
    return t, rec.gyro_rad_s, rec.accel_m_s2


def ms_dup(rec, seed: int):
    """Stamps floored to STAMP_QUANTUM_S, and DUPLICATE_FRACTION of the messages sent twice."""
    rng = np.random.default_rng(seed)
    t = np.floor(rec.t_s / STAMP_QUANTUM_S + 1e-9) * STAMP_QUANTUM_S
    reps = np.where(rng.random(t.size) < DUPLICATE_FRACTION, 2, 1)
    return np.repeat(t, reps), np.repeat(rec.gyro_rad_s, reps, 0), np.repeat(
        rec.accel_m_s2, reps, 0)


def burst(rec, seed: int, size: int | None = None):
    """Native samples stamped on arrival in packets of ``size``: each packet's samples get the
    true time of its last sample, + 1 us per sample (strictly increasing); packet phase
    ``seed`` mod ``size``; sample 0 kept."""
    size = size or max(2, int(round(rec.rate_hz * BURST_S)))
    phase = seed % size
    n = rec.t_s.size
    last = np.minimum((np.arange(n) + phase) // size * size + size - 1 - phase, n - 1)
    t = rec.t_s[last] + 1e-6 * (np.arange(n) - (last - size + 1))
    t = np.maximum.accumulate(np.maximum(t, rec.t_s))  # arrival is never before sampling
    t[0] = rec.t_s[0]
    return t, rec.gyro_rad_s, rec.accel_m_s2


def retime(t_s, max_gap_s: float = 0.1, window_s: float = 0.5):
    """A causal sensor clock from stamps that may be late (taken on delivery): an experiment
    for the ``*_retimed`` variants, not the navigator's rule. The sensor samples uniformly, a
    stamp is never before its sample, so the sample time is the lower envelope of the stamps:
    s_k = min(t_k, s_{k-1} + T) + the smallest lateness t_j - s_j of the last ``window_s``
    (catch-up after a drop), T = (t_k - t_0) / k since the last gap (a step over
    ``max_gap_s``: s_k = t_k, T restarts)."""
    t = np.asarray(t_s, dtype=float)
    out = np.empty_like(t)
    out[0] = t[0]
    t0, k0 = t[0], 0
    period = math.nan
    late = []  # (t_j, lateness t_j - s_j) of the window
    for k in range(1, t.size):
        if t[k] - out[k - 1] > max_gap_s or not math.isfinite(period) and k - k0 < 2:
            if t[k] - out[k - 1] > max_gap_s:
                t0, k0 = t[k], k
                late.clear()
            out[k] = t[k]
            if k - k0 >= 1:
                period = (t[k] - t0) / (k - k0)
            continue
        s_k = min(t[k], out[k - 1] + period)
        late.append((t[k], t[k] - s_k))
        while late and late[0][0] < t[k] - window_s:
            late.pop(0)
        if t[k] - t0 > window_s:  # a full window: catch up by its smallest lateness
            s_k += min(x for _, x in late)
        out[k] = max(s_k, out[k - 1] + 1e-9)
        period = (t[k] - t0) / (k - k0)
    return out


def transform_for(variant: str, rate_hz: float, seed: int):
    """The transform of ``variant`` at ``rate_hz`` (None: native), or False when the variant
    does not apply to the recording."""
    if variant == "native":
        return None
    if variant == "ms_dup":
        return lambda rec: ms_dup(rec, seed)
    if variant == "burst":
        return lambda rec: burst(rec, seed)
    if variant == "burst_retimed":
        return lambda rec: (retime(burst(rec, seed)[0]), rec.gyro_rad_s, rec.accel_m_s2)
    if variant == "native_retimed":
        return lambda rec: (retime(rec.t_s), rec.gyro_rad_s, rec.accel_m_s2)
    if variant.startswith("jitter"):  # jitterN: +-N % of the period
        fraction = float(variant[6:]) / 100.0
        return lambda rec: jitter(rec, seed, fraction)
    target = float(variant[-3:])
    k = factor(rate_hz, target)
    if not k or (target == 200.0 and rate_hz < 300.0):
        return False
    average = variant.startswith("avg")
    return lambda rec: decimate(rec, k, average)


def run_variant(entry, variant, args, cfg, work, rate_hz, seed):
    tf = transform_for(variant, rate_hz, seed)
    if tf is False:
        return None
    name = f"{entry.key}__{variant}_{seed}"
    t0 = time.perf_counter()
    try:
        row = acc.evaluate(entry, args.data_root, args.out, work, cfg, transform=tf, name=name)
    except Exception as err:  # noqa: BLE001 - a crash is a result of this bench
        return {"key": entry.key, "variant": variant, "error": f"{type(err).__name__}: {err}"}
    row["variant"] = variant
    row["wall_s"] = time.perf_counter() - t0
    summary = args.out / name / "summary.json"
    if summary.is_file():
        s = json.loads(summary.read_text())
        row["rejected"] = {k: v for k, v in s.get("rejections", {}).items() if v}
        row["gaps"] = s.get("gaps")
        row["realignments"] = s.get("realignments")
    return row


def _f(x, fmt="{:.3f}"):
    return acc._f(x, fmt)


def table(rows) -> str:
    head = ("| recording | variant | rate Hz | strides | footsteps seen | RMSE / closure m | "
            "x native | inside (whole) | inside (start) | inside (cfit) | median d | NEES/dof "
            "(cfit) | rejected | gaps / realign |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    native = {r["key"]: r for r in rows if r.get("variant") == "native"}
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['key']} | {r['variant']} | {r['error']} |")
            continue
        err = r.get("rmse_m", r.get("closure_h_m"))
        base = native.get(r["key"], {})
        base_err = base.get("rmse_m", base.get("closure_h_m"))
        ratio = err / base_err if (err is not None and base_err) else None
        rej = ", ".join(f"{k} {v}" for k, v in (r.get("rejected") or {}).items()) or "0"
        lines.append(
            f"| {r['key']} | {r['variant']}{'' if not r.get('draw') else ' #' + str(r['draw'])} | "
            f"{_f(r.get('rate_hz'), '{:.1f}')} | "
            f"{r.get('strides')} | {acc._pct(r.get('footsteps_with_stance'))} | {_f(err)} | "
            f"{_f(ratio, '{:.2f}')} | {acc._pct(r.get('containment'))} | "
            f"{acc._pct(r.get('containment_start_fit', r.get('containment')))} | "
            f"{acc._pct(r.get('containment_cfit'))} | "
            f"{_f(r.get('median_d', r.get('end_mahalanobis')), '{:.2f}')} | "
            f"{_f(r.get('nees_cfit'), '{:.2f}')} | {rej} | {r.get('gaps')} / "
            f"{r.get('realignments')} |")
    return "\n".join(lines)


def class_table(rows) -> str:
    """Per gait class and variant: mean / worst error and pooled containments."""
    lines = ["| class | variant | recordings x draws | mean RMSE / closure m | worst m | inside "
             "(whole) | inside (start) | inside (cfit) | native, same recordings: mean / inside "
             "(whole) |", "|---|---|---|---|---|---|---|---|---|"]
    variants = sorted({r["variant"] for r in rows if "variant" in r}, key=_order)
    for cls in ("walk", "fast walk", "run"):
        for v in variants:
            rs = [r for r in rows if r.get("variant") == v and r.get("gait_class") == cls
                  and r.get("truth_points")]
            if not rs:
                continue
            errs = [r.get("rmse_m", r.get("closure_h_m")) for r in rs]
            errs = [e for e in errs if e is not None and math.isfinite(e)]
            n = sum(r["truth_points"] for r in rs)
            pool = [sum(r.get(k, 0) for r in rs) / n for k in
                    ("truth_inside", "truth_inside_start", "truth_inside_cfit")]
            keys = {r["key"] for r in rs}
            nat = [r for r in rows if r.get("variant") == "native" and r["key"] in keys
                   and r.get("truth_points")]
            nat_errs = [r.get("rmse_m", r.get("closure_h_m")) for r in nat]
            nat_n = sum(r["truth_points"] for r in nat)
            nat_in = (sum(r.get("truth_inside", 0) for r in nat) / nat_n) if nat_n else None
            lines.append(f"| {cls} | {v} | {len(keys)} x {len(rs) // max(1, len(keys))} | "
                         f"{_f(float(np.mean(errs)))} | {_f(max(errs))} | "
                         + " | ".join(acc._pct(p) for p in pool)
                         + f" | {_f(float(np.mean(nat_errs)) if nat_errs else None)} / "
                         f"{acc._pct(nat_in)} |")
    return "\n".join(lines)


def report(rows) -> str:
    return ("# Rate and stamp robustness, `NavConfig()` for every variant\n\n"
            + class_table(rows) + "\n\n" + table(rows) + "\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", dest="data_root", type=Path, default=acc.DEFAULT_DATA)
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    ap.add_argument("--only", default="", help="comma list of dataset keys")
    ap.add_argument("--variants", default=",".join(DEFAULT_VARIANTS),
                    help=f"comma list of {', '.join(VARIANTS)}, jitterN")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--tabulate", nargs="+", type=Path, metavar="JSON",
                    help="only print the tables of earlier runs' rate_robustness.json (a later "
                         "file's rows replace the earlier ones of the same recording and "
                         "variant)")
    ap.add_argument("--seed", type=int, default=SEED)
    ap.add_argument("--stamp-seeds", type=int, default=2,
                    help="draws of each stamp variant (jitter20, ms_dup, burst)")
    args = ap.parse_args(argv)
    if args.tabulate:
        merged = {}
        for path in args.tabulate:
            try:
                rows = json.loads(path.read_text())
            except (OSError, ValueError) as err:
                print(f"rate_robustness: cannot read {path}: {err}", file=sys.stderr)
                return 2
            for key_variant in {(r["key"], r["variant"]) for r in rows}:
                merged[key_variant] = [r for r in rows
                                       if (r["key"], r["variant"]) == key_variant]
        order = {e.key: i for i, e in enumerate(datasets.DATASETS)}
        rows = [r for kv in sorted(merged, key=lambda kv: (order.get(kv[0], 99),
                                                          _order(kv[1])))
                for r in merged[kv]]
        print(report(rows))
        return 0
    if not args.data_root.is_dir():
        print(f"rate_robustness: recordings not found at {args.data_root}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    try:
        cfg = NavConfig().replace(**acc.parse_overrides(args.set))
    except ConfigError as err:
        print(f"rate_robustness: {err}", file=sys.stderr)
        return 2
    only = set(filter(None, args.only.split(",")))
    variants = [v for v in args.variants.split(",") if v]
    unknown = [v for v in variants if v not in VARIANTS and not _is_jitter(v)]
    if unknown:
        print(f"rate_robustness: unknown variants {unknown} (known: {VARIANTS})", file=sys.stderr)
        return 2
    rows = []
    with tempfile.TemporaryDirectory(prefix="rate_bags_") as work:
        for entry in datasets.DATASETS:
            if entry.truth == "none" or (only and entry.key not in only):
                continue
            rate = entry.load(args.data_root).rate_hz
            runs = [(v, s) for v in variants
                    for s in range(args.stamp_seeds if v in STAMP_VARIANTS or _is_jitter(v)
                                   else 1)]
            for v, s in runs:
                seed = s if v.startswith("burst") else args.seed + 1000 * s + _order(v)
                row = run_variant(entry, v, args, cfg, Path(work), rate, seed)
                if row is None:
                    continue
                row["draw"] = s
                rows.append(row)
                err = row.get("rmse_m", row.get("closure_h_m"))
                print(f"{entry.key} {v} ({s}): " + (row["error"] if "error" in row else
                      f"{_f(row.get('rate_hz'), '{:.1f}')} Hz, {row.get('strides')} strides, "
                      f"err {_f(err)} m, inside {acc._pct(row.get('containment'))} / start "
                      f"{acc._pct(row.get('containment_start_fit'))} / cfit "
                      f"{acc._pct(row.get('containment_cfit'))}, rejected "
                      f"{row.get('rejected')}"), flush=True)
    text = report(rows)
    (args.out / "rate_robustness.md").write_text(text)
    with open(args.out / "rate_robustness.json", "w") as fh:
        json.dump(rows, fh, indent=1, default=str)
    print()
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
