"""demo: `make demo`'s job works offline and live (zupt_node + live replay over real DDS)."""

import re
import subprocess
import sys


def _run(args, timeout):
    return subprocess.run([sys.executable, "-m", "zupt_ros.cli.demo", *args], capture_output=True,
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
    """At twice real time (800 Hz). The IMU topic is best effort (REP-2003 sensor QoS), so a
    loaded machine may drop a few messages; the exact no-drop check over DDS is in
    test_node_process.py. Here: (nearly) every sample reaches the node and the loop closes."""
    r = _run(["--rate", "2"], 170)
    assert r.returncode == 0, r.stderr
    assert "live: zupt_node over DDS" in r.stdout, r.stdout + r.stderr
    m = re.search(r"(\d+) IMU samples navigated by the node", r.stdout)
    assert m and int(m.group(1)) >= 0.99 * 16334, r.stdout
    assert "0 samples rejected" in r.stdout
    assert _closure(r.stdout) < 0.06
