"""What the gate's start-up costs on clipped recordings (a diagnostic, not a configuration).

The gate learns a gyro axis's ceiling from two flat tops at one level (`input_gate.GyroCeiling`),
so the first clipped strides of a recording navigate unflagged: their hidden rotation is lost,
the filter believes its attitude, and the touchdown's impossible innovation goes into the
biases. This script runs the accuracy bench twice per recording: as it is, then with every
`GyroCeiling` starting at the levels the first pass ended with (an oracle: information from
later in the same recording; never a default). The difference is the start-up's cost.

    PYTHONPATH=. python bench/clip_startup_oracle.py [--only key1,key2]

Measured (branch sim, 2026-12-18): Koroglu runs 30/51/53/56/60/66 RMSE
4.85/2.34/2.00/0.80/0.95/2.97 -> 3.49/2.07/1.90/0.77/0.78/1.08 m (mean 2.32 -> 1.68 m);
Koroglu 34 / 35 0.194 / 0.453 -> 0.186 / 0.325 m. In simulation (`bench/sim_touchdown_fit.py`,
range learnt vs given) the same start-up takes a clipped jog at 600 deg/s from 0.27 to 4.3 m.

With the gated ZUPT holding the biases (branch su, `ekf._bias_held_update`): as is -> ceilings
set, runs 4.85/2.00/1.60/0.74/0.94/2.96 -> 3.41/1.83/1.73/0.71/0.57/1.08 m (mean 2.18 -> 1.55 m);
Koroglu 34 / 35 0.195 / 0.269 -> 0.186 / 0.496 m. What remains is the clips flagged late (run
66's first clipped y strides, run 30's short x / z tops), no longer the biases. The ceiling
from one flat top (`input_gate.CEILING_TOPS`, branch su) then took the runs to 1.70 m mean.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import accuracy_real_walks as arw  # noqa: E402

from zupt_ros.core import input_gate  # noqa: E402

KEYS = ("koroglu_34,koroglu_35,koroglu_running_30,koroglu_running_51,koroglu_running_53,"
        "koroglu_running_56,koroglu_running_60,koroglu_running_66")


def _bench(key: str, levels):
    """One accuracy-bench pass of ``key``; ``levels``: None, or the starting ceilings of the
    `GyroCeiling`s in the order they are made. Returns (its printed line, the ceilings)."""
    created = []
    original = input_gate.GyroCeiling.__init__

    def init(self, *a, **k):
        original(self, *a, **k)
        if levels is not None and len(created) < len(levels):
            self.ceiling = list(levels[len(created)])
        created.append(self)

    input_gate.GyroCeiling.__init__ = init
    out = io.StringIO()
    try:
        with contextlib.redirect_stdout(out):
            arw.main(["--only", key, "--out", f"/tmp/clip_startup_oracle/{key}"])
    finally:
        input_gate.GyroCeiling.__init__ = original
    line = next((x for x in out.getvalue().splitlines() if x.startswith(key + ":")), "?")
    return line, [list(c.ceiling) for c in created]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", default=KEYS)
    args = ap.parse_args()
    for key in args.only.split(","):
        plain, learnt = _bench(key, None)
        oracle, _ = _bench(key, learnt)
        print(f"as is:        {plain}\nceilings set: {oracle}", flush=True)


if __name__ == "__main__":
    main()
