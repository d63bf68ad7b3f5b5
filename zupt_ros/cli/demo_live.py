"""Live demo: `zupt_node` in its own process, the sample bag replayed into it over DDS.

This is what a ROS user does with ``ros2 run zupt_ros zupt_node`` and ``ros2 bag play``; here the
bag is played with ``zupt_replay --live`` (``ros2 bag`` is not available without a ROS install).
The demo listens to ``/zupt_node/pose``, ``/zupt_node/analytic_pose`` and ``/diagnostics`` and
returns the final pose, the filter's sigmas and the analytic bounds.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path


def _config_path() -> Path:
    here = Path(__file__).resolve().parents[1]  # the zupt_ros package directory
    for c in (here.parent / "config" / "zupt.yaml",
              Path(sys.prefix) / "share" / "zupt_ros" / "config" / "zupt.yaml"):
        if c.exists():
            return c
    raise FileNotFoundError("config/zupt.yaml not found")


def run_live(bag: Path, rate: float, timeout_s: float = 120.0, config_path=None) -> dict:
    """Run the node (parameters from ``config_path``, default the shipped config/zupt.yaml)
    and the live replay; return the summary printed by `zupt_demo`."""
    # A private DDS domain unless the user chose one, so the demo hears only itself.
    os.environ.setdefault("ROS_DOMAIN_ID", str(random.randint(101, 200)))
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseWithCovarianceStamped

    node_cmd = [sys.executable, "-m", "zupt_ros.ros.node", "--ros-args", "--params-file",
                str(config_path or _config_path()), "-r", "imu:=/imu/data_raw"]
    node_proc = subprocess.Popen(node_cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    rclpy.init()
    listener = rclpy.create_node("zupt_demo_listener")
    got = {"pose": None, "analytic": None, "diag": None, "poses": 0}

    def on_pose(msg):
        got["pose"] = msg
        got["poses"] += 1

    def on_analytic(msg):
        got["analytic"] = msg

    def on_diag(msg):
        for status in msg.status:
            if status.name.startswith("zupt_node"):
                got["diag"] = {kv.key: kv.value for kv in status.values}

    listener.create_subscription(PoseWithCovarianceStamped, "/zupt_node/pose", on_pose, 1000)
    listener.create_subscription(PoseWithCovarianceStamped, "/zupt_node/analytic_pose",
                                 on_analytic, 1000)
    listener.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
    replay = None
    try:
        deadline = time.monotonic() + 30.0
        while listener.count_publishers("/imu/data_raw") == 0 and (
                listener.count_subscribers("/imu/data_raw") == 0):
            if node_proc.poll() is not None or time.monotonic() > deadline:
                err = node_proc.stderr.read().decode(errors="replace").strip().splitlines()
                raise RuntimeError("zupt_node did not start: " + (err[-1] if err else "?"))
            rclpy.spin_once(listener, timeout_sec=0.1)
        replay = subprocess.Popen(
            [sys.executable, "-m", "zupt_ros.cli.replay_cli", str(bag), "--live", "--rate",
             str(rate), "--wait-for-subscribers", "1", "--quiet"],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        end = time.monotonic() + timeout_s
        while replay.poll() is None and time.monotonic() < end:
            rclpy.spin_once(listener, timeout_sec=0.05)
        if replay.poll() is None:
            raise RuntimeError("live replay did not finish in time")
        if replay.returncode != 0:
            err = replay.stderr.read().decode(errors="replace").strip()
            raise RuntimeError(f"zupt_replay --live failed: {err}")
        drain = time.monotonic() + 3.0  # the last poses and one more diagnostics period
        while time.monotonic() < drain:
            rclpy.spin_once(listener, timeout_sec=0.05)
    finally:
        if replay is not None and replay.poll() is None:
            replay.kill()
        node_proc.send_signal(signal.SIGINT)
        try:
            node_proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            node_proc.kill()
        listener.destroy_node()
        rclpy.try_shutdown()
    if got["pose"] is None or got["diag"] is None:
        raise RuntimeError("no pose or diagnostics received from zupt_node")
    p = got["pose"].pose.pose.position
    d = got["diag"]

    def num(key):
        try:
            return float(d.get(key, "nan"))
        except ValueError:
            return float("nan")

    return {
        "samples": int(num("samples_accepted")), "duration_s": float("nan"),
        "poses_received": got["poses"],
        "final_position_enu_m": [p.x, p.y, p.z],
        "loop_closure_m": float((p.x**2 + p.y**2) ** 0.5),
        "distance_m": num("stride_length_m") * num("strides"), "strides": int(num("strides")),
        "sigma_par_m": num("sigma_parallel_m"), "sigma_perp_m": num("sigma_perpendicular_m"),
        "sigma_par_analytic_m": num("sigma_parallel_analytic_m"),
        "sigma_perp_analytic_m": num("sigma_perpendicular_analytic_m"),
        "rejected": int(num("rejected_total")),
    }
