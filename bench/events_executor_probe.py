"""Probe of rclpy's experimental EventsExecutor (the node does not use it; README, Limitations).

For 5 s it spins one node holding a 100 Hz timer and a subscription fed by a 500 Hz publisher
on the same node, then prints how many timer ticks and messages it delivered and the process's
CPU use. The probe runs in a child process that the parent kills (SIGKILL) after the window: the
executor has been seen to ignore SIGTERM and to hang in shutdown holding the interpreter.

    python bench/events_executor_probe.py
"""

import os
import resource
import subprocess
import sys
import threading
import time

import rclpy
from rclpy.node import Node
from std_msgs.msg import Bool

WINDOW_S = 5.0


def probe() -> int:
    try:
        from rclpy.experimental import EventsExecutor
    except ImportError as err:
        print(f'EventsExecutor not available: {err}')
        return 0
    rclpy.init()
    node = Node('events_executor_probe')
    ticks, msgs = [], []
    node.create_timer(0.01, lambda: ticks.append(time.monotonic()))
    node.create_subscription(Bool, 'events_executor_probe', lambda m: msgs.append(1), 10)
    pub = node.create_publisher(Bool, 'events_executor_probe', 10)
    node.create_timer(0.002, lambda: pub.publish(Bool(data=True)))
    executor = EventsExecutor()
    executor.add_node(node)
    threading.Thread(target=executor.spin, daemon=True).start()
    r0, t0 = resource.getrusage(resource.RUSAGE_SELF), time.monotonic()
    time.sleep(WINDOW_S)
    r1, t1 = resource.getrusage(resource.RUSAGE_SELF), time.monotonic()
    cpu = (r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime) / (t1 - t0)
    print(f'EventsExecutor over {WINDOW_S:.0f} s: timer ticks {len(ticks)} '
          f'(expected about {int(WINDOW_S / 0.01)}), messages {len(msgs)} '
          f'(expected about {int(WINDOW_S / 0.002)}), CPU {100 * cpu:.0f} % of one core')
    sys.stdout.flush()
    os._exit(0)


def main() -> int:
    """Run `probe` in a child process and kill it if it does not end by itself."""
    child = subprocess.Popen([sys.executable, __file__, '--child'], stdout=subprocess.PIPE,
                             text=True)
    try:
        out, _ = child.communicate(timeout=WINDOW_S + 20.0)
        ended = 'ended by itself'
    except subprocess.TimeoutExpired:
        child.kill()
        out, _ = child.communicate()
        ended = 'did not end by itself within 20 s after the window (killed)'
    print(out.strip() or 'EventsExecutor probe printed nothing')
    print(f'probe process {ended}')
    return 0


if __name__ == '__main__':
    sys.exit(probe() if '--child' in sys.argv else main())
