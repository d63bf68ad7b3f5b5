"""demo: `make demo`'s job works offline and live (zupt_node + live replay over real DDS)."""

import re
import subprocess
import sys


def _run(args, timeout):
    return subprocess.run([sys.executable, "-m", "zupt_ros.demo", *args], capture_output=True,
                          text=True, timeout=timeout)


def _closure(out):
    m = re.search(r"loop closure .*?: ([0-9.]+) m", out)
    assert m, out
    return float(m.group(1))


def test_offline_demo_closes_the_sample_loop():
    r = _run(["--offline"], 120)
    assert r.returncode == 0, r.stderr
    assert "offline pipeline" in r.stdout
    assert _closure(r.stdout) < 0.06
    assert re.search(r"analytic bound along [0-9.]+ m, across [0-9.]+ m", r.stdout)


def test_live_demo_runs_the_node_over_dds_with_the_same_result():
    r = _run(["--rate", "8"], 170)
    assert r.returncode == 0, r.stderr
    assert "live: zupt_node over DDS" in r.stdout, r.stdout + r.stderr
    assert "16334 IMU samples navigated by the node" in r.stdout
    assert "0 samples rejected" in r.stdout
    assert _closure(r.stdout) < 0.06
