"""Why clipped gyro samples go unflagged: the input gate's learnt ceilings, sample by sample.

For every Koroglu run (or ``--only`` keys) the recording goes through `InputGate.check` one
sample at a time with ``NavConfig().imu`` (plus ``--set``), and per axis and sign the script
prints the samples at or above ``--min-deg-s`` (default 490: the Koroglu 3DM-GX5 flat tops lie
at 492-512 deg/s) and how many of them the gate flagged, with the unflagged ones split by the
ceiling state of that axis and sign when they came:
- ``none``: no ceiling learnt yet (the flat tops that teach it, or an axis that never learns:
  tops shorter than ``imu.gyro_clip_flat_ms``);
- ``refuted``: a ceiling had been learnt and was refuted (a rate beyond `CEILING_REFUTED` x it);
- ``below``: a ceiling is learnt but the sample lies below ceiling x (1 - ``imu.gyro_clip_band``)
  (the entry / exit of a flat top, a compensated level that drifts), with their median and
  largest depth below the ceiling (%);
and the time the ceiling was first learnt, the learnt level, the refutations, and the length
(samples) of the stretches above the minimum. ``--show N`` lists the first N stretches with
unflagged samples (start s: length / unflagged @ min-max deg/s).

    python bench/clip_flag_diagnostics.py [--data DIR] [--only KEYS] [--set KEY=VALUE]
                                          [--min-deg-s 490] [--show N]
"""

from __future__ import annotations

import math
import sys

import footprint_runs  # noqa: E402  (bench/: the shared command line)
import numpy as np

from zupt_ros.core.input_gate import InputGate

AXES = "xyz"


def analyse(entry, data_root, cfg, min_deg_s, show):
    """Print the per-axis, per-sign flag accounting of one recording (module docstring)."""
    rec = entry.load(data_root)
    t, g, a = rec.t_s, rec.gyro_rad_s, rec.accel_m_s2
    gate = InputGate(cfg.imu)
    n = t.shape[0]
    flags = np.zeros((n, 3), dtype=bool)
    state = np.zeros((n, 3, 2), dtype=np.int8)  # 0 none, 1 learnt, 2 refuted (before sample)
    level = np.full((n, 3, 2), np.nan)
    learnt_at = [[None, None] for _ in range(3)]
    refutations = np.zeros((3, 2), dtype=int)
    had = np.zeros((3, 2), dtype=bool)
    for k in range(n):
        for i, c in enumerate(gate.ceilings):
            for s in (0, 1):
                if c.ceiling[s] is not None:
                    state[k, i, s], level[k, i, s] = 1, c.ceiling[s]
                else:
                    state[k, i, s] = 2 if had[i, s] else 0
        if gate.check(t[k], g[k], a[k]) is not None:
            continue
        if gate.last_clip_gyro is not None:
            flags[k] = gate.last_clip_gyro
        for i, c in enumerate(gate.ceilings):
            for s in (0, 1):
                on = c.ceiling[s] is not None
                if on and learnt_at[i][s] is None:
                    learnt_at[i][s] = t[k]
                if on:
                    had[i, s] = True
                elif state[k, i, s] == 1:
                    refutations[i, s] += 1
    band = cfg.imu.gyro_clip_band
    print(f"== {entry.key}: {n} samples, flagged per axis {flags.sum(axis=0).tolist()}, "
          f"band {100 * band:.1f} %")
    deg = np.degrees(g)
    for i in range(3):
        for s, sign in ((0, 1.0), (1, -1.0)):
            v = sign * deg[:, i]
            high = v >= min_deg_s
            if not high.any():
                continue
            un = high & ~flags[:, i]
            cat = state[:, i, s]
            edges = np.diff(np.concatenate(([0], high.astype(np.int8), [0])))
            starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
            below = un & (cat == 1)
            depth = 100.0 * (1.0 - np.radians(v[below]) / level[below, i, s])
            when = learnt_at[i][s]
            c = gate.ceilings[i].ceiling[s]
            print(f"  {AXES[i]}{'+-'[s]}: {int(high.sum())} samples >= {min_deg_s:.0f} deg/s in "
                  f"{starts.size} stretches (length median {np.median(ends - starts):.0f}, max "
                  f"{int((ends - starts).max())}); unflagged {int(un.sum())}: none "
                  f"{int((un & (cat == 0)).sum())}, refuted {int((un & (cat == 2)).sum())}, below "
                  f"{int(below.sum())}" + (f" (depth median {np.median(depth):.1f} %, max "
                                           f"{depth.max():.1f} %)" if below.any() else "")
                  + f"; learnt at {'never' if when is None else f'{when:.2f} s'}, level "
                  f"{'-' if c is None else f'{math.degrees(c):.1f}'} deg/s, refuted "
                  f"{refutations[i, s]} x")
            if show:
                rows = [f"{t[a_]:.2f}:{b_ - a_}/{int(un[a_:b_].sum())}@{v[a_:b_].min():.0f}-"
                        f"{v[a_:b_].max():.0f}" for a_, b_ in zip(starts, ends, strict=True)
                        if un[a_:b_].any()]
                print("     " + " ".join(rows[:show]) + (" ..." if len(rows) > show else ""))


def main(argv=None) -> int:
    ap = footprint_runs.parser(__doc__.splitlines()[0])
    ap.add_argument("--min-deg-s", type=float, default=490.0)
    ap.add_argument("--show", type=int, default=0)
    args = ap.parse_args(argv)
    cfg, entries = footprint_runs.config_and_entries(args.set, args.only)
    for entry in entries:
        analyse(entry, args.data, cfg, args.min_deg_s, args.show)
    return 0


if __name__ == "__main__":
    sys.exit(main())
