"""False gyro clip flags of the learnt ceiling on unclipped simulated gaits (a guard, printed).

`input_gate.CEILING_TOPS` flat tops at one level make a ceiling. A smooth simulated apex must
not pass for a flat top: per gait preset, rate and noise, over ``--seeds`` 30-s walks with no
gyro range (nothing clips), the flags the gate raises (all must be 0), and the largest |gyro|.

    PYTHONPATH=. python bench/clip_single_top_guard.py [--seeds 5]
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from zupt_ros.core.config import NavConfig
from zupt_ros.core.input_gate import CEILING_TOPS, InputGate
from zupt_ros.core.sim import ImuNoise, simulate_walk

G = 9.80665


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=5)
    args = ap.parse_args()
    print(f"CEILING_TOPS = {CEILING_TOPS}")
    for arw_deg_sqrt_h in (0.5, 2.0, 10.0):
        noise = ImuNoise(math.radians(arw_deg_sqrt_h) / 60.0, 1e-3 * G)
        for rate_hz in (100.0, 200.0):
            for gait in ("walk", "fast_walk", "jog", "run"):
                flags, peak = 0, 0.0
                for seed in range(1, args.seeds + 1):
                    w = simulate_walk(30, rate_hz=rate_hz, gait=gait, seed=seed, noise=noise,
                                      mounting_rpy_rad=(0.05, -0.1, 0.0))
                    clip = InputGate(NavConfig().imu).check_batch(
                        w.t_s, w.gyro_rad_s, w.accel_m_s2)[2]
                    flags += int(clip.sum())
                    peak = max(peak, float(np.degrees(np.abs(w.gyro_rad_s).max())))
                print(f"ARW {arw_deg_sqrt_h:4.1f} deg/sqrt(h) {rate_hz:5.0f} Hz {gait:9s}: "
                      f"flags {flags} (peak {peak:.0f} deg/s)", flush=True)


if __name__ == "__main__":
    main()
