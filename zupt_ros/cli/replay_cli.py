"""``zupt_replay``: replay IMU bags through the ZUPT navigator, offline or onto a live topic.

Offline (default), no DDS involved:

    zupt_replay walk_bag --out result            # trajectory.csv, summary.json, summary.csv,
                                                 # output_bag/ (mcap), report.png
    zupt_replay a_bag b_bag c.bag --out results --jobs 3   # one subdirectory per bag
    zupt_replay walk_bag --out result --config my_zupt.yaml --topic /imu/data_raw --force

Live: publish a bag's Imu messages (bytes and header stamps unchanged) at ``--rate`` times real
time, paced by the bag's receive times like ``ros2 bag play``, for a running ``zupt_node``:

    zupt_replay walk_bag --live --rate 2 --live-topic /zupt_node/imu

Inputs: ROS 2 bag directories (mcap or sqlite3) and ROS 1 ``.bag`` files. ``--topic`` may be
omitted when the bag has exactly one sensor_msgs/msg/Imu topic. Bad input (missing or ambiguous
topic, wrong type, corrupt / truncated / empty bag, unwritable or existing ``--out`` without
``--force``, bad config, ``--out`` being written by another zupt_replay run): one line on stderr,
exit status 2, nothing written. With several bags, a bag that cannot be replayed is reported on
one line and listed in summary.csv with ``status`` failed and its ``error``; the other bags'
outputs are kept and the exit status is 1 (2 when no bag could be replayed: nothing written).
A run claims ``--out`` with a lock file next to it (``.NAME.lock``, flock: released by the kernel
if the process dies), so two runs never write the same ``--out``. Output is staged in a hidden
directory next to ``--out`` (holding an ``INCOMPLETE`` marker with the writer's pid) and renamed
at the end; an interrupted run (Ctrl-C, SIGTERM: exit 130) leaves that staging directory, says
where, and never touches an existing ``--out``; the next run into the same ``--out`` removes such
stale staging directories (it holds the lock, so their writers are gone) and says so. ``--force``
replaces an existing ``--out`` only after the new output is complete, and only if it is a
previous zupt_replay output (holds summary.csv): the previous one is moved aside
(``.NAME.old-*``) and deleted; a run stopped during that deletion leaves it, and the next run
into the same ``--out`` removes it and says so (had the stop come between the two renames,
leaving no ``--out``, the previous output is moved back instead).

Also runnable as ``python -m zupt_ros.cli.replay_cli``. rclpy is imported only with ``--live``.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import csv
import fcntl
import math
import os
import shutil
import signal
import sys
import tempfile
import time
from pathlib import Path

from zupt_ros.core.config import ConfigError, NavConfig
from zupt_ros.core.input_gate import bunched_stamps_warning
from zupt_ros.io import bagio

PROG = "zupt_replay"
EXIT_SOME_FAILED = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130
INCOMPLETE_MARKER = "INCOMPLETE"
SUMMARY_CSV = "summary.csv"
#: Columns of summary.csv (one row per bag; dotted names index into summary.json).
SUMMARY_CSV_COLUMNS = (
    "name", "status", "bag", "topic", "samples", "duration_s", "rate_hz", "strides", "distance_m",
    "stance_fraction", "loop_closure_m.horizontal", "loop_closure_m.3d",
    "loop_closure_m.horizontal_percent_of_distance", "final_sigma_m.filter.par",
    "final_sigma_m.filter.perp", "final_sigma_m.analytic.par", "final_sigma_m.analytic.perp",
    "gait.stride_period_s", "gait.stance_s", "gait.stride_length_m", "gait.mean_speed_mps",
    "samples_per_s", "error", "output_dir",
)
STATUS_OK, STATUS_FAILED = "ok", "failed"


class UsageError(Exception):
    """Bad command line or input: one line on stderr, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line instead of usage + message
        raise UsageError(message)


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}")
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog=PROG, description="Replay IMU bags through the ZUPT navigator (offline), "
                "or publish them for a running zupt_node (--live).")
    p.add_argument("bags", nargs="+", type=Path, metavar="BAG",
                   help="ROS 2 bag directory (mcap / sqlite3) or ROS 1 .bag file")
    p.add_argument("--topic", help="sensor_msgs/msg/Imu topic (default: the only one)")
    p.add_argument("--config", type=Path, metavar="FILE.yaml",
                   help="navigator parameters (config/zupt.yaml layout; default: the defaults)")
    p.add_argument("--out", type=Path, metavar="DIR", help="output directory (offline mode)")
    p.add_argument("--force", action="store_true",
                   help="replace an existing --out (a previous zupt_replay output)")
    p.add_argument("--jobs", type=_positive_int, default=1, metavar="N",
                   help="bags replayed in parallel processes (default 1)")
    p.add_argument("--publish-rate-hz", type=_positive_float, metavar="HZ",
                   help="output bag rate (default: node.publish_rate_hz of the config, 50)")
    p.add_argument("--no-report", action="store_true", help="skip report.png")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no summary lines")
    live = p.add_argument_group("live mode")
    live.add_argument("--live", action="store_true",
                      help="publish the bag's Imu messages with rclpy instead of replaying")
    live.add_argument("--live-topic", help="topic to publish on (default: the bag's topic)")
    live.add_argument("--rate", type=_positive_float, default=1.0,
                      help="playback speed, times real time (default 1)")
    live.add_argument("--wait-for-subscribers", type=int, default=0, metavar="N",
                      help="wait until N subscribers are matched before publishing (default 0)")
    live.add_argument("--wait-timeout", type=_positive_float, default=30.0, metavar="S",
                      help="give up waiting for subscribers after S seconds (default 30)")
    live.add_argument("--queue-depth", type=_positive_int, default=1000,
                      help="publisher history depth (reliable QoS, keep last; a reliable "
                      "subscriber lagging further behind loses messages; default 1000)")
    return p


# ---------------------------------------------------------------------------------------------
# Progress bar (stderr, only on a terminal)
# ---------------------------------------------------------------------------------------------


class Progress:
    """A one-line progress bar on ``stream``; silent unless enabled (a TTY and not --quiet)."""

    def __init__(self, total: int | None, label: str, stream=None, enabled: bool = True,
                 min_interval_s: float = 0.2):
        self.total = total
        self.label = label
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.min_interval_s = min_interval_s
        self._t0 = time.perf_counter()
        self._last = -math.inf
        self._drawn = False

    def __call__(self, done: int) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if now - self._last < self.min_interval_s and not (self.total and done >= self.total):
            return
        self._last = now
        rate = done / max(now - self._t0, 1e-9)
        if self.total:
            frac = min(done / self.total, 1.0)
            bar = "#" * int(30 * frac) + "." * (30 - int(30 * frac))
            text = f"\r{self.label} [{bar}] {100 * frac:5.1f}% {done}/{self.total} msgs"
        else:
            text = f"\r{self.label} {done} msgs"
        self.stream.write(f"{text} {rate / 1000:.1f}k/s")
        self.stream.flush()
        self._drawn = True

    def close(self) -> None:
        if self._drawn:
            self.stream.write("\n")
            self.stream.flush()
            self._drawn = False


def _progress_enabled(args) -> bool:
    return not args.quiet and sys.stderr.isatty()


# ---------------------------------------------------------------------------------------------
# Inputs
# ---------------------------------------------------------------------------------------------


def _load_config(path: Path | None) -> NavConfig:
    if path is None:
        return NavConfig()
    if not path.is_file():
        raise UsageError(f"config file not found: {path}")
    try:
        return NavConfig.from_yaml(path)  # the core's one set of file rules
    except ConfigError as err:  # starts with the file name
        raise UsageError(f"bad config {err}") from None


def _check_bag(bag: Path, topic: str | None) -> tuple[str, int]:
    """(topic, message count) of a bag's Imu topic; UsageError for anything unusable."""
    try:
        stream = bagio.iter_imu_messages(bag, topic)
        chosen = stream.topic
        stream.close()
    except bagio.BagError as err:
        raise UsageError(str(err)) from None
    return chosen, _message_count(bag, chosen)


def _message_count(bag: Path, topic: str) -> int:
    """Messages on ``topic`` from the bag's index (for the progress bar)."""
    from rosbags.highlevel import AnyReader

    try:
        with AnyReader([bag], default_typestore=bagio.ros2_typestore()) as reader:
            return sum(c.msgcount for c in reader.connections if c.topic == topic)
    except Exception as err:  # rosbags raises many kinds for damaged files
        raise UsageError(f"cannot read bag {bag}: corrupt or truncated "
                         f"({type(err).__name__})") from None


def _bag_names(bags: list[Path]) -> list[str]:
    """Subdirectory names: the bag's name (stem for .bag files; for a ROS 2 directory named
    ``bag``, its parent's name), made unique with _2, _3..."""
    names, seen = [], {}
    for bag in bags:
        path = bag.resolve()
        base = path.stem if path.is_file() else path.name
        if base in ("bag", "rosbag", "") and path.parent.name:
            base = path.parent.name
        base = base.lstrip(".") or "bag"
        count = seen.get(base, 0) + 1
        seen[base] = count
        names.append(base if count == 1 else f"{base}_{count}")
    return names


# ---------------------------------------------------------------------------------------------
# Staged output
# ---------------------------------------------------------------------------------------------


def _claim(out: Path) -> tuple[Path, int]:
    """Claim ``out`` for this process: an exclusive flock on ``.NAME.lock`` next to it (the
    kernel releases it if the process dies). Returns (lock path, fd); UsageError naming the
    holder's pid when another run holds it."""
    lock = out.parent / f".{out.name}.lock"
    while True:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            owner = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise UsageError(f"output {out} is being written by another {PROG} run (pid "
                             f"{owner}); wait for it to finish or choose another --out") from None
        try:
            same = os.fstat(fd).st_ino == os.stat(lock).st_ino
        except FileNotFoundError:  # the previous holder removed it after we opened it
            same = False
        if same:
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
            return lock, fd
        os.close(fd)


def _partials(out: Path) -> list[Path]:
    """This tool's staging directories for ``out`` (hidden, holding the INCOMPLETE marker)."""
    return sorted(p for p in out.parent.glob(f".{out.name}.partial-*")
                  if p.is_dir() and not p.is_symlink() and (p / INCOMPLETE_MARKER).is_file())


def _olds(out: Path) -> list[Path]:
    """Previous outputs moved aside by `_Staging.commit` (``.NAME.old-*``: empty, or holding
    ``previous``) and not deleted: that run was stopped while deleting them."""
    return sorted(p for p in out.parent.glob(f".{out.name}.old-*")
                  if p.is_dir() and not p.is_symlink()
                  and {c.name for c in p.iterdir()} <= {"previous"})


def _remove_trees(paths, what: str, suffix: str, quiet: bool) -> None:
    """Remove the directories ``paths`` and, unless ``quiet``, say so in one line on stderr:
    "removed N <what> (size MB): names<suffix>"."""
    size = sum(_tree_bytes(p) for p in paths)
    for p in paths:
        shutil.rmtree(p, ignore_errors=True)
    if not quiet:
        print(f"{PROG}: removed {len(paths)} {what} ({size / 1e6:.1f} MB): "
              f"{', '.join(p.name for p in paths)}{suffix}", file=sys.stderr)


def _tree_bytes(path: Path) -> int:
    total = 0
    for root, _, files in os.walk(path):
        for f in files:
            try:
                total += os.lstat(os.path.join(root, f)).st_size
            except OSError:
                pass
    return total


class _Staging:
    """A hidden staging directory next to ``out``, renamed onto ``out`` by `commit`; ``out`` is
    claimed (`_claim`) for the whole run and released by `release`."""

    def __init__(self, out: Path, force: bool, quiet: bool = False):
        self.out = out
        self.force = force
        self.path = None
        self._lock = self._fd = None
        parent = out.parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
            self._lock, self._fd = _claim(out)
        except OSError as err:
            raise UsageError(f"cannot write output {out}: {err.strerror or err}") from None
        try:
            self._remove_old(quiet)
            self._check_out()
            self._remove_stale(quiet)
            self.path = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=parent))
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(self.path, 0o777 & ~umask)  # mkdtemp makes it private (0700)
            (self.path / INCOMPLETE_MARKER).write_text(
                f"{PROG} was writing here and did not finish; the output is incomplete.\n"
                f"pid {os.getpid()}\n")
        except BaseException as err:  # nothing written yet: leave no trace
            self.discard()
            self.release()
            if isinstance(err, OSError):
                raise UsageError(f"cannot write output {out}: {err.strerror or err}") from None
            raise

    def _check_out(self) -> None:
        out = self.out
        if out.exists() or out.is_symlink():
            if not self.force:
                raise UsageError(f"output exists: {out} (use --force to replace it)")
            if not out.is_dir() or out.is_symlink():
                raise UsageError(f"output {out} exists and is not a directory; not replacing it")
            if any(out.iterdir()) and not (out / SUMMARY_CSV).is_file():
                raise UsageError(f"output {out} is not a zupt_replay output (no {SUMMARY_CSV}); "
                                 "not replacing it")

    def _remove_stale(self, quiet: bool) -> None:
        """Remove staging directories of interrupted runs into the same ``out``: we hold the
        claim, so no live run is writing them."""
        stale = _partials(self.out)
        if not stale:
            return
        _remove_trees(stale, f"stale partial output(s) of interrupted runs into {self.out}",
                      "", quiet)

    def _remove_old(self, quiet: bool) -> None:
        """Remove the previous outputs an interrupted `commit` left aside (``.NAME.old-*``);
        if ``out`` is missing (stopped between its two renames), move the last one back."""
        olds = _olds(self.out)
        if not olds:
            return
        restored = None
        if not (self.out.exists() or self.out.is_symlink()):
            keep = [p for p in olds if (p / "previous" / SUMMARY_CSV).is_file()]
            if keep:
                restored = max(keep, key=lambda p: p.stat().st_mtime)
                os.rename(restored / "previous", self.out)
        _remove_trees(olds, f"previous output(s) of {self.out} left by an interrupted "
                      "replacement",
                      f"; moved {restored.name}/previous back to {self.out}" if restored else "",
                      quiet)

    def commit(self) -> None:
        (self.path / INCOMPLETE_MARKER).unlink()
        old = None
        if self.out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.old-", dir=self.out.parent))
            os.rename(self.out, old / "previous")
        os.rename(self.path, self.out)
        self.path = None
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)

    def discard(self) -> None:
        if self.path is not None:
            shutil.rmtree(self.path, ignore_errors=True)
            self.path = None

    def release(self) -> None:
        """Give up the claim on ``out`` (the lock file is removed while still held)."""
        if self._fd is not None:
            try:
                os.unlink(self._lock)
            except OSError:
                pass
            os.close(self._fd)
            self._fd = None


def _flat(summary: dict, dotted: str):
    value = summary
    for part in dotted.split("."):
        if not isinstance(value, dict):
            return None
        value = value.get(part)
    return value


def write_summary_csv(path: Path, rows: list[tuple]) -> None:
    """summary.csv: one row per (name, output_dir, summary[, status, error]) with
    `SUMMARY_CSV_COLUMNS` (status defaults to ok)."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(SUMMARY_CSV_COLUMNS)
        for name, out_dir, summary, *rest in rows:
            status, error = (list(rest) + [STATUS_OK, ""])[:2] if rest else (STATUS_OK, "")
            fixed = {"name": name, "output_dir": out_dir, "status": status, "error": error}
            row = []
            for col in SUMMARY_CSV_COLUMNS:
                value = fixed[col] if col in fixed else _flat(summary, col)
                row.append("" if value is None else (f"{value:.9g}" if isinstance(value, float)
                                                     else value))
            w.writerow(row)


def _replay_one(bag: str, out_dir: str, cfg: NavConfig, topic: str | None, count: int,
                publish_rate_hz: float | None, report: bool, progress=None) -> dict:
    """Worker: replay one bag into ``out_dir`` (created if missing); returns the summary."""
    from zupt_ros.cli.replay import replay_bag

    Path(out_dir).mkdir(exist_ok=True)
    res = replay_bag(bag, out_dir, cfg, topic=topic, publish_rate_hz=publish_rate_hz,
                     write_report=report, progress=progress, expected_messages=count)
    return res.summary


def _one_line(err: BaseException) -> str:
    text = " ".join(str(err).split())
    if isinstance(err, (UsageError, bagio.BagError)):
        return text or type(err).__name__
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


def _replay_one_kept(bag: str, out_dir: str, cfg: NavConfig, topic: str | None, count: int,
                     publish_rate_hz: float | None, report: bool, progress=None) -> tuple:
    """`_replay_one` for one bag of many: (STATUS_OK, summary) or (STATUS_FAILED, one-line
    reason) with the bag's partial ``out_dir`` removed; never raises for a bad bag."""
    try:
        return STATUS_OK, _replay_one(bag, out_dir, cfg, topic, count, publish_rate_hz, report,
                                      progress)
    except Exception as err:  # any failure of this bag is this bag's status, not the run's
        shutil.rmtree(out_dir, ignore_errors=True)
        return STATUS_FAILED, _one_line(err)


def _worker_init() -> None:
    # Ctrl-C goes to the whole process group: the parent handles it and cancels the pool.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _run_offline(args, cfg: NavConfig) -> int:
    if args.out is None:
        raise UsageError("give --out DIR (or --live to publish the bag)")
    for opt in ("live_topic",):
        if getattr(args, opt) is not None:
            raise UsageError(f"--{opt.replace('_', '-')} applies to --live only")
    multi = len(args.bags) > 1
    if not multi:
        checked = [_check_bag(args.bags[0], args.topic)]
    else:  # a bad bag among many is that bag's status (reported, listed), not the run's
        checked = []
        for bag in args.bags:
            try:
                checked.append(_check_bag(bag, args.topic))
            except UsageError as err:
                checked.append(str(err))
    names = _bag_names(args.bags)
    staging = _Staging(args.out, args.force, quiet=args.quiet)
    try:
        targets = [staging.path / name if multi else staging.path for name in names]
        if not multi:
            (topic, count), = checked
            bar = Progress(count, names[0], enabled=_progress_enabled(args))
            try:
                summary = _replay_one(str(args.bags[0]), str(targets[0]), cfg, topic, count,
                                      args.publish_rate_hz, not args.no_report, bar)
            finally:
                bar.close()
            rows = [(names[0], ".", summary)]
            _print_line(args, names[0], summary)
        elif args.jobs > 1:
            rows = _run_pool(args, cfg, names, targets, checked)
        else:
            rows = []
            for bag, name, target, check in zip(args.bags, names, targets, checked,
                                                strict=True):
                if isinstance(check, str):
                    result = (STATUS_FAILED, check)
                else:
                    topic, count = check
                    bar = Progress(count, name, enabled=_progress_enabled(args))
                    try:
                        result = _replay_one_kept(str(bag), str(target), cfg, topic, count,
                                                  args.publish_rate_hz, not args.no_report, bar)
                    finally:
                        bar.close()
                rows.append(_row(args, bag, name, result))
        failed = [r for r in rows if len(r) > 3 and r[3] == STATUS_FAILED]
        if failed and len(failed) == len(rows):
            raise UsageError(f"no bag could be replayed ({len(rows)} failed); nothing written")
        write_summary_csv(staging.path / SUMMARY_CSV, rows)
        staging.commit()
    except KeyboardInterrupt:
        raise _Interrupted(staging.path) from None
    except bagio.BagError as err:
        staging.discard()
        raise UsageError(str(err)) from None
    except OSError as err:
        staging.discard()
        raise UsageError(f"cannot write output {args.out}: {err.strerror or err}") from None
    except BaseException:
        staging.discard()
        raise
    finally:
        staging.release()
    if failed and not args.quiet:
        print(f"{PROG}: {len(failed)} of {len(rows)} bags failed (status in "
              f"{args.out / SUMMARY_CSV}); the others' outputs are in {args.out}",
              file=sys.stderr)
    return EXIT_SOME_FAILED if failed else 0


def _row(args, bag, name: str, result: tuple) -> tuple:
    """A summary.csv row of one bag of many; prints its line (stdout ok, stderr failed)."""
    status, value = result
    if status == STATUS_OK:
        _print_line(args, name, value)
        return (name, name, value, STATUS_OK, "")
    print(f"{PROG}: error: {bag}: {value}", file=sys.stderr)
    return (name, "", {"bag": str(bag)}, STATUS_FAILED, value)


def _run_pool(args, cfg, names, targets, checked) -> list:
    results = [None] * len(names)
    for i, check in enumerate(checked):
        if isinstance(check, str):
            results[i] = (STATUS_FAILED, check)
    with concurrent.futures.ProcessPoolExecutor(max_workers=args.jobs,
                                                initializer=_worker_init) as pool:
        futures = {
            pool.submit(_replay_one_kept, str(bag), str(target), cfg, check[0], check[1],
                        args.publish_rate_hz, not args.no_report): i
            for i, (bag, target, check) in enumerate(zip(args.bags, targets, checked,
                                                         strict=True))
            if not isinstance(check, str)
        }
        bar = Progress(len(futures), "bags", enabled=_progress_enabled(args))
        try:
            done = 0
            for fut in concurrent.futures.as_completed(futures):
                i = futures[fut]
                try:
                    results[i] = fut.result()
                except concurrent.futures.process.BrokenProcessPool as err:
                    shutil.rmtree(targets[i], ignore_errors=True)
                    results[i] = (STATUS_FAILED, f"worker process died ({_one_line(err)})")
                done += 1
                bar(done)
        except BaseException:
            for fut in futures:
                fut.cancel()
            raise
        finally:
            bar.close()
    return [_row(args, bag, name, result)
            for bag, name, result in zip(args.bags, names, results, strict=True)]


def _print_line(args, name: str, summary: dict) -> None:
    if args.quiet:
        return
    closure = summary["loop_closure_m"]["horizontal"]
    closure_text = "n/a" if closure is None else f"{closure:.3f} m"
    print(f"{name}: {summary['samples']} samples, {summary['duration_s']:.2f} s, "
          f"{summary['strides']} strides, {summary['distance_m']:.2f} m, end - start "
          f"(horizontal) {closure_text}, {summary['samples_per_s']:.0f} samples/s")
    bunched = bunched_stamps_warning(summary.get("short_step_fraction"))
    if bunched:
        print(f"{PROG}: warning: {name}: {bunched}", file=sys.stderr)


class _Interrupted(Exception):
    def __init__(self, staging: Path):
        super().__init__(str(staging))
        self.staging = staging


# ---------------------------------------------------------------------------------------------
# Live mode
# ---------------------------------------------------------------------------------------------


def _run_live(args) -> int:
    if len(args.bags) != 1:
        raise UsageError("--live plays exactly one bag")
    for opt, flag in (("out", "--out"), ("force", "--force"), ("publish_rate_hz",
                      "--publish-rate-hz"), ("config", "--config"), ("no_report",
                      "--no-report")):
        if getattr(args, opt) not in (None, False):
            raise UsageError(f"{flag} does not apply to --live")
    if args.jobs != 1:
        raise UsageError("--jobs does not apply to --live")
    if args.wait_for_subscribers < 0:
        raise UsageError("--wait-for-subscribers must be >= 0")
    bag = args.bags[0]
    topic, count = _check_bag(bag, args.topic)
    out_topic = args.live_topic or topic

    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Imu

    context = rclpy.Context()
    rclpy.init(context=context)
    node = None
    try:
        node = rclpy.create_node("zupt_replay", context=context)
        qos = QoSProfile(depth=args.queue_depth, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE)
        pub = node.create_publisher(Imu, out_topic, qos)
        if args.wait_for_subscribers:
            deadline = time.monotonic() + args.wait_timeout
            while pub.get_subscription_count() < args.wait_for_subscribers:
                if time.monotonic() > deadline:
                    raise UsageError(f"no {args.wait_for_subscribers} subscriber(s) on "
                                     f"{out_topic} after {args.wait_timeout:g} s")
                time.sleep(0.02)
        bar = Progress(count, out_topic, enabled=_progress_enabled(args))
        try:
            sent, wall = _play(bag, topic, pub, args.rate, bar)
        finally:
            bar.close()
        acked = pub.wait_for_all_acked(rclpy.duration.Duration(seconds=10.0))
        _check_sent(bag, topic, sent, count)
        if not acked and not args.quiet:
            print(f"{PROG}: warning: reliable subscribers did not acknowledge every message "
                  "within 10 s", file=sys.stderr)
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
    if not args.quiet:
        print(f"published {sent} messages from {topic} on {out_topic} in {wall:.2f} s "
              f"(x{args.rate:g} real time)")
    return 0


def _play(bag: Path, topic: str, pub, rate: float, progress) -> tuple[int, float]:
    """Publish the topic's raw messages (CDR; ROS 1 converted) paced by bag time / rate."""
    from rosbags.highlevel import AnyReader

    sent = 0
    t_start = time.monotonic()
    try:
        with AnyReader([bag], default_typestore=bagio.ros2_typestore()) as reader:
            conns = [c for c in reader.connections if c.topic == topic]
            ros1 = not reader.is2
            typestore = bagio.ros1_typestore() if ros1 else None
            t0_ns = None
            for conn, t_ns, raw in reader.messages(connections=conns):
                if t0_ns is None:
                    t0_ns = t_ns
                due = t_start + (t_ns - t0_ns) / 1e9 / rate
                delay = due - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                data = typestore.ros1_to_cdr(raw, conn.msgtype) if ros1 else raw
                pub.publish(bytes(data))
                sent += 1
                if sent % 256 == 0:
                    progress(sent)
    except (KeyboardInterrupt, UsageError):
        raise
    except Exception as err:
        raise UsageError(f"cannot read bag {bag}: corrupt or truncated "
                         f"({type(err).__name__}: {err})") from None
    progress(sent)
    return sent, time.monotonic() - t_start


def _check_sent(bag: Path, topic: str, sent: int, count: int) -> None:
    if sent != count:
        raise UsageError(f"bag {bag} is corrupt: its index lists {count} messages on {topic}, "
                         f"{sent} could be read and published")


# ---------------------------------------------------------------------------------------------
# Entry point
# ---------------------------------------------------------------------------------------------


def _sigterm(signum, frame):  # pragma: no cover - exercised by a subprocess
    raise KeyboardInterrupt


def main(argv=None) -> int:
    """Command-line entry point; returns the exit status."""
    previous = None
    try:
        previous = signal.signal(signal.SIGTERM, _sigterm)
    except ValueError:  # not the main thread
        previous = None
    try:
        args = build_parser().parse_args(argv)
        if args.live:
            return _run_live(args)
        cfg = _load_config(args.config)
        return _run_offline(args, cfg)
    except UsageError as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except _Interrupted as err:
        print(f"{PROG}: interrupted; partial output left in {err.staging} (marked "
              f"{INCOMPLETE_MARKER}; the next run into the same --out removes it); --out not "
              "written", file=sys.stderr)
        return EXIT_INTERRUPTED
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    status = main()
    if status == EXIT_INTERRUPTED:
        # Leave at once with 130: a KeyboardInterrupt arriving during interpreter shutdown
        # would turn the exit into "killed by SIGINT" (-2).
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)
    sys.exit(status)
