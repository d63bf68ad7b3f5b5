"""Throughput of zupt_ros.io.bagio on a 10-minute 800 Hz Imu bag (480,000 messages).

Prints messages/s for: writing (mcap, and mcap + zstd), read_imu_bag (whole topic into arrays),
iter_imu_messages (the streaming reader the replay tool uses, item by item), and for reference
rosbags' own generic deserializer. Target: streaming >= 30,000 messages/s including decoding.
With ``--import-rss`` it also prints the peak RSS of ``zupt_import`` (a fresh process each) on
generic CSVs of 200,000 and 2,000,000 rows: the CSV is streamed, so the peak must not grow
with the file's length.

    .venv/bin/python bench/bench_bagio.py [--minutes 10] [--rate-hz 800] [--import-rss]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader

from zupt_ros.io.bagio import iter_imu_messages, read_imu_bag, ros2_typestore, write_imu_bag


def _rate(n: int, seconds: float) -> str:
    return f'{n / seconds:>12,.0f} msg/s  ({seconds:6.2f} s)'


def _write_csv(path: Path, rows: int) -> None:
    """A headerless generic log (t s, gyro rad/s, accel m/s^2) at 400 Hz, written in blocks."""
    rng = np.random.default_rng(2)
    with open(path, 'w') as fh:
        for start in range(0, rows, 100_000):
            n = min(100_000, rows - start)
            moving = (np.arange(start, start + n) % 400) >= 200
            gyro = rng.normal(0, 0.01, (n, 3)) + moving[:, None] * rng.normal(0, 3.0, (n, 3))
            accel = ([0.0, 0.0, 9.81] + rng.normal(0, 0.02, (n, 3))
                     + moving[:, None] * rng.normal(0, 8.0, (n, 3)))
            t = np.arange(start, start + n) / 400.0
            np.savetxt(fh, np.column_stack([t, gyro, accel]), fmt='%.9g', delimiter=',')


def import_rss(rows_list=(200_000, 2_000_000)) -> None:
    """Peak RSS (MB) and time of one zupt_import process per CSV size."""
    print('zupt_import of a generic CSV (streamed; peak RSS of the process):')
    with tempfile.TemporaryDirectory() as tmp:
        for rows in rows_list:
            src = Path(tmp) / f'log_{rows}.csv'
            _write_csv(src, rows)
            cmd = [sys.executable, '-m', 'zupt_ros.cli.import_cli', str(src), '--out',
                   str(Path(tmp) / f'bag_{rows}'), '--time-column', '0', '--gyro-columns',
                   '1,2,3', '--accel-columns', '4,5,6', '--gyro-units', 'rad/s',
                   '--accel-units', 'm/s2']
            start = time.perf_counter()
            proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                    cwd=tmp)  # the zupt_ros of PYTHONPATH, not of the cwd
            _, status, usage = os.wait4(proc.pid, 0)
            elapsed = time.perf_counter() - start
            err = proc.stderr.read().decode().strip()
            if status != 0:
                raise SystemExit(f'zupt_import failed: {err}')
            size_mb = src.stat().st_size / 1e6
            print(f'  {rows:>9,} rows ({size_mb:6.1f} MB CSV): peak RSS '
                  f'{usage.ru_maxrss / 1024:6.1f} MB, {elapsed:6.1f} s, '
                  f'{rows / elapsed:>9,.0f} rows/s')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--minutes', type=float, default=10.0)
    parser.add_argument('--rate-hz', type=float, default=800.0)
    parser.add_argument('--import-rss', action='store_true',
                        help='only the zupt_import peak-RSS figures (200k and 2M rows)')
    args = parser.parse_args()
    if args.import_rss:
        import_rss()
        return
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
