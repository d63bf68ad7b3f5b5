"""Where a process's resident memory is, by kind of mapping (`/proc/<pid>/smaps`).

`rss_by_kind(pid)` sums the Rss of each mapping into: ``heap`` (the brk heap: glibc's main
arena), ``anon`` (unnamed anonymous mappings: glibc's other arenas, large mallocs, thread
stacks, numpy buffers > 128 kB), ``shm`` (/dev/shm: Fast DDS shared-memory segments), ``file``
(everything else: code and data of the libraries), plus the number of mappings and of anonymous
ones (a count that grows hints at mmap'd allocations not given back). kB.

``python bench/memmaps.py PID [--every-s 60]`` prints a row per sample until the process ends
(used beside `soak_node.py` / `soak_control.py`, which print the same columns every minute).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

KINDS = ("heap", "anon", "shm", "file")


def rss_by_kind(pid: int) -> dict:
    """Rss per kind of mapping of process ``pid``, kB; plus ``maps`` / ``anon_maps`` counts."""
    out = dict.fromkeys(KINDS, 0)
    out["maps"] = out["anon_maps"] = 0
    kind = "file"
    for line in Path(f"/proc/{pid}/smaps").read_text().splitlines():
        head = line.split(maxsplit=5)
        if "-" in head[0] and not head[0].endswith(":"):  # a mapping's first line
            name = head[5].strip() if len(head) > 5 else ""
            if name == "[heap]":
                kind = "heap"
            elif name.startswith("/dev/shm/"):
                kind = "shm"
            elif name == "" or name.startswith("[anon") or name.startswith("[stack"):
                kind = "anon"
                out["anon_maps"] += 1
            else:
                kind = "file"
            out["maps"] += 1
        elif head[0] == "Rss:":
            out[kind] += int(head[1])
    return out


def format_kinds(k: dict) -> str:
    """One line: MB per kind and the mapping counts."""
    return (" ".join(f"{n} {k[n] / 1024:.2f}" for n in KINDS)
            + f" MB; {k['maps']} maps ({k['anon_maps']} anon)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("pid", type=int)
    ap.add_argument("--every-s", type=float, default=60.0)
    args = ap.parse_args(argv)
    t0 = time.monotonic()
    while Path(f"/proc/{args.pid}").exists():
        try:
            k = rss_by_kind(args.pid)
        except (FileNotFoundError, ProcessLookupError):
            break
        print(f"t {(time.monotonic() - t0) / 60:6.2f} min: total "
              f"{sum(k[n] for n in KINDS) / 1024:.2f} MB; {format_kinds(k)}", flush=True)
        time.sleep(args.every_s)
    return 0


if __name__ == "__main__":
    sys.exit(main())
