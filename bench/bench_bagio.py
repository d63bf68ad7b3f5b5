"""Throughput of zupt_ros.io.bagio on a 10-minute 800 Hz Imu bag (480,000 messages).

Prints messages/s for: writing (mcap, and mcap + zstd), read_imu_bag (whole topic into arrays),
iter_imu_messages (the streaming reader the replay tool uses, item by item), and for reference
rosbags' own generic deserializer. Target: streaming >= 30,000 messages/s including decoding.

    .venv/bin/python bench/bench_bagio.py [--minutes 10] [--rate-hz 800]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader

from zupt_ros.io.bagio import iter_imu_messages, read_imu_bag, ros2_typestore, write_imu_bag


def _rate(n: int, seconds: float) -> str:
    return f'{n / seconds:>12,.0f} msg/s  ({seconds:6.2f} s)'


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--minutes', type=float, default=10.0)
    parser.add_argument('--rate-hz', type=float, default=800.0)
    args = parser.parse_args()
    n = int(round(args.minutes * 60.0 * args.rate_hz))
    rng = np.random.default_rng(1)
    t_s = 1000.0 + np.arange(n) / args.rate_hz
    gyro_rad_s = rng.normal(0.0, 1.0, (n, 3))
    accel_m_s2 = rng.normal(0.0, 1.0, (n, 3)) + [0.0, 0.0, 9.81]
    print(f'{n:,} sensor_msgs/msg/Imu messages ({args.minutes:g} min at {args.rate_hz:g} Hz)')
    with tempfile.TemporaryDirectory() as tmp:
        for label, kw in (('write mcap', {}), ('write mcap+zstd', {'compress': True})):
            bag = Path(tmp) / label.replace(' ', '_').replace('+', '_')
            start = time.perf_counter()
            write_imu_bag(bag, t_s, gyro_rad_s, accel_m_s2, **kw)
            elapsed = time.perf_counter() - start
            size_mb = sum(p.stat().st_size for p in bag.iterdir()) / 1e6
            print(f'{label:<28}{_rate(n, elapsed)}  {size_mb:.1f} MB')
        bag = Path(tmp) / 'write_mcap'

        start = time.perf_counter()
        rec = read_imu_bag(bag)
        print(f'{"read_imu_bag":<28}{_rate(len(rec), time.perf_counter() - start)}')

        start = time.perf_counter()
        count = 0
        gyro_sum = 0.0
        for _t, gyro, _accel, _frame in iter_imu_messages(bag):
            gyro_sum += gyro[0]
            count += 1
        print(f'{"iter_imu_messages":<28}{_rate(count, time.perf_counter() - start)}')
        if count != n or len(rec) != n:
            raise SystemExit(f'message count mismatch: {count}, {len(rec)} != {n}')

        limit = min(n, 100_000)
        start = time.perf_counter()
        with AnyReader([bag], default_typestore=ros2_typestore()) as reader:
            for k, (conn, _t, raw) in enumerate(reader.messages()):
                reader.deserialize(raw, conn.msgtype)
                if k + 1 >= limit:
                    break
        print(f'{"rosbags deserialize (ref)":<28}{_rate(limit, time.perf_counter() - start)}')


if __name__ == '__main__':
    main()
