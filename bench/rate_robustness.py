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
- ``ms_dup``: native samples, stamps floored to 1 ms (a host clock in ms; at 820 Hz two
  samples share a stamp) and 0.5 % of the messages delivered twice (same stamp and values).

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

from zupt_ros.core.config import NavConfig  # noqa: E402
from zupt_ros.io import datasets  # noqa: E402

DEFAULT_OUT = Path("/tmp/rate_robustness")
VARIANTS = ("native", "avg100", "pick100", "avg200", "pick200", "jitter20", "ms_dup")
JITTER_FRACTION = 0.2  # of the sample period, uniform +-
STAMP_QUANTUM_S = 1e-3
DUPLICATE_FRACTION = 0.005
SEED = 20261218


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


def jitter(rec, seed: int):
    """Native samples with stamps moved by U(-f, f) periods, f = JITTER_FRACTION (< 0.5: the
    order is kept); sample 0 unmoved (stamps stay >= 0)."""
    rng = np.random.default_rng(seed)
    dt = 1.0 / rec.rate_hz
    t = rec.t_s + rng.uniform(-JITTER_FRACTION, JITTER_FRACTION, rec.t_s.size) * dt
    t[0] = rec.t_s[0]
    return t, rec.gyro_rad_s, rec.accel_m_s2


def ms_dup(rec, seed: int):
    """Stamps floored to STAMP_QUANTUM_S, and DUPLICATE_FRACTION of the messages sent twice."""
    rng = np.random.default_rng(seed)
    t = np.floor(rec.t_s / STAMP_QUANTUM_S + 1e-9) * STAMP_QUANTUM_S
    reps = np.where(rng.random(t.size) < DUPLICATE_FRACTION, 2, 1)
    return np.repeat(t, reps), np.repeat(rec.gyro_rad_s, reps, 0), np.repeat(
        rec.accel_m_s2, reps, 0)


def transform_for(variant: str, rate_hz: float, seed: int):
    """The transform of ``variant`` at ``rate_hz`` (None: native), or False when the variant
    does not apply to the recording."""
    if variant == "native":
        return None
    if variant in ("jitter20", "ms_dup"):
        fn = jitter if variant == "jitter20" else ms_dup
        return lambda rec: fn(rec, seed)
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
    name = f"{entry.key}__{variant}"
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
            f"| {r['key']} | {r['variant']} | {_f(r.get('rate_hz'), '{:.1f}')} | "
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
    lines = ["| class | variant | recordings | mean RMSE / closure | worst | inside (whole) | "
             "inside (start) | inside (cfit) |", "|---|---|---|---|---|---|---|---|"]
    variants = [v for v in VARIANTS if any(r.get("variant") == v for r in rows)]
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
            lines.append(f"| {cls} | {v} | {len(rs)} | {_f(float(np.mean(errs)))} | "
                         f"{_f(max(errs))} | " + " | ".join(acc._pct(p) for p in pool) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", dest="data_root", type=Path, default=acc.DEFAULT_DATA)
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    ap.add_argument("--only", default="", help="comma list of dataset keys")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--seed", type=int, default=SEED)
    args = ap.parse_args(argv)
    if not args.data_root.is_dir():
        print(f"rate_robustness: recordings not found at {args.data_root}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    overrides = {}
    for item in args.set:
        key, _, text = item.partition("=")
        import yaml

        overrides[key] = yaml.safe_load(text)
    cfg = NavConfig().replace(**overrides)
    only = set(filter(None, args.only.split(",")))
    variants = [v for v in args.variants.split(",") if v]
    rows = []
    with tempfile.TemporaryDirectory(prefix="rate_bags_") as work:
        for entry in datasets.DATASETS:
            if entry.truth == "none" or (only and entry.key not in only):
                continue
            rate = entry.load(args.data_root).rate_hz
            for i, v in enumerate(variants):
                row = run_variant(entry, v, args, cfg, Path(work), rate, args.seed + i)
                if row is None:
                    continue
                rows.append(row)
                err = row.get("rmse_m", row.get("closure_h_m"))
                print(f"{entry.key} {v}: " + (row["error"] if "error" in row else
                      f"{_f(row.get('rate_hz'), '{:.1f}')} Hz, {row.get('strides')} strides, "
                      f"err {_f(err)} m, inside {acc._pct(row.get('containment'))} / start "
                      f"{acc._pct(row.get('containment_start_fit'))} / cfit "
                      f"{acc._pct(row.get('containment_cfit'))}, rejected "
                      f"{row.get('rejected')}"), flush=True)
    text = ("# Rate and stamp robustness, `NavConfig()` for every variant\n\n"
            + class_table(rows) + "\n\n" + table(rows) + "\n")
    (args.out / "rate_robustness.md").write_text(text)
    with open(args.out / "rate_robustness.json", "w") as fh:
        json.dump(rows, fh, indent=1, default=str)
    print()
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
