"""Does the navigation depend on how the IMU is mounted? The recordings re-expressed in rotated
body frames, against their truth.

For each recording with truth (`accuracy_real_walks`' loaders and metrics, one default
`NavConfig()`), the samples are navigated as recorded and re-expressed in a rotated sensor
frame b' = R b: gyro' = R gyro, accel' = R accel (rad/s, m/s^2), the time stamps unchanged:

- (a) the 23 non-identity signed axis permutations with det R = +1 (every recording): each
  keeps every axis on an axis, so a clipped flat top stays a flat top on one axis (with its
  sign possibly flipped). A frame-free pipeline gives the same horizontal track up to a
  rotation about the vertical (the start heading is read from the body axes) and rounding, so
  the rigid-fit RMSE, the loop closure and the containment must agree to rounding;
- (b) ``--random N`` uniformly random rotations (seeded), on the recordings whose native
  navigation flags no clipped gyro sample only (the Koroglu runs' flat tops are flat on no
  axis once mixed): expected equal statistically (the samples' rounding is mixed); measured
  equal to rounding too.

Per recording it prints the native RMSE (loops: horizontal end - start) and containment, the
worst and median over each set of rotations, the largest |RMSE - native| over each set,
strides detected (native, min-max), and the clipped samples per gyro axis (native; the
permutations' counts mapped back to the native axes must be the native ones).

Measured (19 recordings, 1536 s on a loaded 2-core machine): |RMSE - native| <= 5e-10 m over the
permutations, <= 6e-13 m over the random rotations, containment, strides and clip counts
identical. Before the gyro scale error's per-step turn was taken about the vertical (it was the
Euler yaw of the sensor x axis): up to 7 mm on the walks and 0.44 m on run 53 with x vertical,
6 mm on a random rotation.

Navigation is `Navigator.run` on the whole arrays (the replay tool's pipeline without the bag;
the same numbers to rounding), so the native column can differ from
`accuracy_real_walks` by rounding of the bag's stamps only.

    PYTHONPATH=. python bench/mounting_robustness.py [--data DIR] [--only k1,k2]
        [--random 8] [--seed 1] [--perms all|N] [--out results.csv]
"""

from __future__ import annotations

import argparse
import csv
import itertools
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import accuracy_real_walks as acc  # noqa: E402

from zupt_ros.core.config import NavConfig  # noqa: E402
from zupt_ros.core.pipeline import Navigator  # noqa: E402
from zupt_ros.io import datasets  # noqa: E402


def signed_permutations() -> list[np.ndarray]:
    """The 24 signed 3x3 permutation matrices with det +1, the identity first."""
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            r = np.zeros((3, 3))
            r[range(3), perm] = signs
            if np.linalg.det(r) > 0.5:
                out.append(r)
    out.sort(key=lambda r: not np.array_equal(r, np.eye(3)))
    return out


def random_rotations(n: int, seed: int) -> list[np.ndarray]:
    """``n`` rotation matrices drawn uniformly on SO(3) (QR of a Gaussian matrix)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        q, r = np.linalg.qr(rng.standard_normal((3, 3)))
        q = q @ np.diag(np.sign(np.diag(r)))
        if np.linalg.det(q) < 0:
            q[:, 0] = -q[:, 0]
        out.append(q)
    return out


def label(r: np.ndarray) -> str:
    """'+y-x+z' style name of a signed permutation (row i: which native axis, which sign);
    'rot(a,b,c)' with the rotation vector in deg otherwise."""
    if np.allclose(np.abs(r), np.round(np.abs(r))):
        return "".join(("+" if r[i, j] > 0 else "-") + "xyz"[j]
                       for i in range(3) for j in range(3) if r[i, j])
    from scipy.spatial.transform import Rotation

    v = np.degrees(Rotation.from_matrix(r).as_rotvec())
    return "rot({:.0f},{:.0f},{:.0f})".format(*v)


def navigate(rec, rot: np.ndarray, cfg: NavConfig):
    """Navigate ``rec`` re-expressed in b' = rot b; the arrays the accuracy metrics read, the
    strides and the clip counts per gyro axis of b'."""
    nav = Navigator(cfg)
    res = nav.run(rec.t_s, rec.gyro_rad_s @ rot.T, rec.accel_m_s2 @ rot.T)
    arrays = {"t_s": res.t_s, "position": res.position,
              "position_covariance": res.position_covariance, "aligned": res.aligned,
              "stance": res.stance}
    clips = np.array([res.clipped.get(f"clipped_gyro_{a}", 0) for a in "xyz"])
    return arrays, nav.gait.strides, clips


def metrics(entry, data_root: Path, arrays) -> dict:
    """RMSE (loops: horizontal closure) m and containment of one navigation (acc's rules)."""
    row: dict = {}
    if entry.truth == "closed_loop":
        end = arrays["position"][-1]
        err = np.array([[end[1], end[0]]])
        p = arrays["position_covariance"][-1]
        cov = np.array([[[p[1, 1], p[1, 0]], [p[0, 1], p[0, 0]]]])
        d = acc.mahalanobis(err, cov)
        row.update(rmse_m=float(math.hypot(end[0], end[1])),
                   containment=float(d[0] <= acc.D_MAX))
    elif entry.truth in ("mocap", "umn_mocap"):
        acc._mocap(entry, data_root, arrays, row, None)
    elif entry.truth in ("gcp", "gcp_wcf"):
        acc._gcp(entry, data_root, arrays, row, None)
    return {"rmse_m": row.get("rmse_m", math.nan),
            "containment": row.get("containment", math.nan)}


def _stats(vals):
    v = np.asarray(vals, float)
    return (float(np.max(v)), float(np.median(v))) if v.size else (math.nan, math.nan)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=acc.DEFAULT_DATA)
    ap.add_argument("--only", default="", help="comma list of dataset keys")
    ap.add_argument("--random", type=int, default=8, help="random rotations per clean walk")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--perms", default="all",
                    help="'all' (23 non-identity signed permutations) or the first N of them")
    ap.add_argument("--out", type=Path, default=None, help="per-rotation CSV")
    args = ap.parse_args(argv)
    if not args.data.is_dir():
        print(f"mounting_robustness: recordings not found at {args.data} (give --data DIR)",
              file=sys.stderr)
        return 2
    cfg = NavConfig()
    perms = signed_permutations()[1:]
    if args.perms != "all":
        perms = perms[:int(args.perms)]
    rands = random_rotations(args.random, args.seed)
    only = set(filter(None, args.only.split(",")))
    rows_csv = []
    table = []
    t0 = time.perf_counter()
    for entry in datasets.DATASETS:
        if entry.truth == "none" or (only and entry.key not in only):
            continue
        try:
            rec = entry.load(args.data)
        except (OSError, ValueError) as err:
            print(f"{entry.key}: load failed: {err}", flush=True)
            continue
        results = {}
        sets = [("native", [np.eye(3)]), ("perm", perms), ("random", rands)]
        for kind, rots in sets:
            if kind == "random" and results["native"][0][2].any():
                continue  # a clipped recording: its flat tops are on no axis once mixed
            for rot in rots:
                arrays, strides, clips = navigate(rec, rot, cfg)
                m = metrics(entry, args.data, arrays)
                # clip counts back on the native axes: b'_i = +-b_j  ->  native j gets i's count
                back = (np.abs(rot).T @ clips).round().astype(int) if kind != "random" else clips
                results.setdefault(kind, []).append((m, strides, back, label(rot)))
                rows_csv.append({"key": entry.key, "kind": kind, "rotation": label(rot),
                                 "rmse_m": m["rmse_m"], "containment": m["containment"],
                                 "strides": strides,
                                 "clipped_gyro_native_axes": "/".join(map(str, back))})
        nat_m, nat_s, nat_c, _ = results["native"][0]
        line = {"key": entry.key, "rmse": nat_m["rmse_m"], "cont": nat_m["containment"],
                "strides": nat_s, "clips": nat_c}
        for kind in ("perm", "random"):
            rs = results.get(kind, [])
            e = [r[0]["rmse_m"] for r in rs]
            c = [r[0]["containment"] for r in rs]
            line[kind] = {
                "n": len(rs), "rmse_worst": _stats(e)[0], "rmse_median": _stats(e)[1],
                "cont_worst": float(np.min(c)) if c else math.nan,
                "cont_median": float(np.median(c)) if c else math.nan,
                "d_rmse_max": float(np.max(np.abs(np.array(e) - nat_m["rmse_m"])))
                if e else math.nan,
                "worst_label": rs[int(np.argmax(e))][3] if e else "",
                "strides": (min(r[1] for r in rs), max(r[1] for r in rs)) if rs else None,
                "clips_same": all(np.array_equal(r[2], nat_c) for r in rs),
            }
        table.append(line)
        p = line["perm"]
        print(f"{entry.key}: native {nat_m['rmse_m']:.4f} m {100 * nat_m['containment']:.0f} %"
              f", perms worst {p['rmse_worst']:.4f} ({p['worst_label']}) max|d| "
              f"{p['d_rmse_max']:.2e} m, strides {nat_s} / {p['strides']}, clips "
              f"{'/'.join(map(str, nat_c))} same={p['clips_same']}", flush=True)
    print()
    print(f"Mounting robustness, NavConfig() defaults, {len(perms)} signed permutations, "
          f"{args.random} random rotations (seed {args.seed}); {time.perf_counter() - t0:.0f} s")
    print("RMSE m (loops: horizontal closure), containment % (3-sigma); 'worst/median' over the "
          "rotations; max|dRMSE|: largest change from native over the set")
    hdr = (f"{'recording':22s} {'native':>14s} {'perm worst/median':>22s} {'max|dRMSE|':>10s} "
           f"{'perm cont w/med':>15s} {'random worst/median':>22s} {'max|dRMSE|':>10s} "
           f"{'rand cont w/med':>15s} "
           f"{'strides nat / perm / rand':>26s} {'gyro clips x/y/z':>18s} {'perm clips':>10s}")
    print(hdr)
    for ln in table:
        p, r = ln["perm"], ln["random"]

        def pair(a, b, fmt="{:.3f}"):
            return "—" if not math.isfinite(a) else f"{fmt.format(a)}/{fmt.format(b)}"

        pct = "{:.0f}"
        print(f"{ln['key']:22s} {ln['rmse']:7.3f} {100 * ln['cont']:4.0f} % "
              f"{pair(p['rmse_worst'], p['rmse_median']):>22s} {p['d_rmse_max']:10.1e} "
              f"{pair(100 * p['cont_worst'], 100 * p['cont_median'], pct):>15s} "
              f"{pair(r['rmse_worst'], r['rmse_median']):>22s} {r['d_rmse_max']:10.1e} "
              f"{pair(100 * r['cont_worst'], 100 * r['cont_median'], pct):>15s} "
              f"{str(ln['strides']) + ' / ' + str(p['strides']) + ' / ' + str(r['strides']):>26s}"
              f" {'/'.join(map(str, ln['clips'])):>18s} {str(p['clips_same']):>10s}")
    if args.out is not None:
        with open(args.out, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows_csv[0]))
            w.writeheader()
            w.writerows(rows_csv)
        print(f"written: {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
