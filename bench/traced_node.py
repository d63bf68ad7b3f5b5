"""zupt_node with tracemalloc: where the node's Python objects grow (`soak_node.py --tracemalloc`).

``python bench/traced_node.py DIR [zupt_node arguments]``: starts tracemalloc (``--frames``
frames a block, default 1), runs `zupt_ros.ros.node.main`, and every ``--every-s`` seconds
(default 60) dumps a snapshot to DIR/snapshot_<k>.tracemalloc (k = 1, 2, ...), also at exit.
`compare` prints the top growths between two snapshots by source line (size and count of the
blocks still allocated), with the tracemalloc overhead itself filtered out:

    python bench/traced_node.py --compare DIR/snapshot_3.tracemalloc DIR/snapshot_12.tracemalloc
"""

from __future__ import annotations

import argparse
import sys
import threading
import tracemalloc
from pathlib import Path

_OWN = (tracemalloc.Filter(False, tracemalloc.__file__), tracemalloc.Filter(False, __file__))


def _dump(path: Path) -> None:
    tracemalloc.take_snapshot().filter_traces(_OWN).dump(str(path))


def _dumper(out: Path, every_s: float, stop: threading.Event) -> None:
    k = 0
    while not stop.wait(every_s):
        k += 1
        _dump(out / f'snapshot_{k}.tracemalloc')


def compare(first: str, last: str, top: int = 25) -> None:
    """Print the largest growths (by source line) from snapshot ``first`` to ``last``."""
    a = tracemalloc.Snapshot.load(first).filter_traces(_OWN)
    b = tracemalloc.Snapshot.load(last).filter_traces(_OWN)
    total_a = sum(s.size for s in a.statistics('filename'))
    total_b = sum(s.size for s in b.statistics('filename'))
    print(f'traced Python memory: {total_a / 1e6:.3f} MB -> {total_b / 1e6:.3f} MB '
          f'({(total_b - total_a) / 1e3:+.1f} kB)')
    for s in b.compare_to(a, 'lineno')[:top]:
        frame = s.traceback[0]
        print(f'{s.size_diff / 1e3:+9.1f} kB {s.count_diff:+7d} blocks (now '
              f'{s.size / 1e3:9.1f} kB {s.count:7d}) {frame.filename}:{frame.lineno}')


def main(argv=None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if args[:1] == ['--compare']:
        compare(args[1], args[2], int(args[3]) if len(args) > 3 else 25)
        return 0
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('dir', type=Path)
    ap.add_argument('--every-s', type=float, default=60.0)
    ap.add_argument('--frames', type=int, default=1)
    own, rest = (args[:args.index('--ros-args')], args[args.index('--ros-args'):]) if (
        '--ros-args' in args) else (args, [])
    opts = ap.parse_args(own)
    opts.dir.mkdir(parents=True, exist_ok=True)
    tracemalloc.start(opts.frames)
    stop = threading.Event()
    thread = threading.Thread(target=_dumper, args=(opts.dir, opts.every_s, stop), daemon=True)
    thread.start()
    from zupt_ros.ros.node import main as node_main
    try:
        return node_main(['zupt_node', *rest])
    finally:
        stop.set()
        _dump(opts.dir / 'snapshot_end.tracemalloc')


if __name__ == '__main__':
    sys.exit(main())
