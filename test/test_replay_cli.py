"""Specification of ``zupt_replay`` (zupt_ros.cli.replay_cli), on real bags written with bagio from
the shipped sample (data/xio_short_walk/bag) and on copies of them damaged on purpose.

Success: exit 0, one line per bag on stdout, nothing on stderr (no progress bar when stderr is
not a terminal), the output directory complete. Failure: exit 2, one line on stderr naming the
problem, no traceback, nothing created or replaced. Interrupted: exit 130, ``--out`` untouched,
the staging directory left with an INCOMPLETE marker. ``--live``: every message arrives at a
real rclpy subscriber with its original header stamp.
"""

import os
import shutil
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from zupt_ros.cli import replay
from zupt_ros.cli.replay_cli import INCOMPLETE_MARKER, SUMMARY_CSV_COLUMNS, Progress, main
from zupt_ros.io import bagio

SAMPLE_BAG = 'data/xio_short_walk/bag'
N_SMALL = 5000  # samples of the small bags: initial rest and a few strides, 12.5 s


@pytest.fixture(scope='module')
def rec(repo_root):
    return bagio.read_imu_bag(repo_root / SAMPLE_BAG)


@pytest.fixture(scope='module')
def bags(rec, tmp_path_factory):
    """Small real bags of the first samples of the sample walk: mcap, sqlite3, ROS 1, plus one
    with two Imu topics, one with a Bool topic too, one with an empty Imu topic and one with no
    Imu topic at all."""
    d = tmp_path_factory.mktemp('bags')
    sl = slice(0, N_SMALL)
    t, g, a = rec.t_s[sl], rec.gyro_rad_s[sl], rec.accel_m_s2[sl]
    out = {
        'mcap': bagio.write_imu_bag(d / 'walk_mcap', t, g, a),
        'sqlite3': bagio.write_imu_bag(d / 'walk_sqlite', t, g, a, storage='sqlite3'),
        'ros1': bagio.write_imu_bag(d / 'walk.bag', t, g, a),
        'later': bagio.write_imu_bag(d / 'walk_later', rec.t_s[2000:7000],
                                     rec.gyro_rad_s[2000:7000], rec.accel_m_s2[2000:7000]),
    }
    # Two Imu topics (and a Bool one): the first raw messages of the mcap bag on both.
    from rosbags.highlevel import AnyReader

    with AnyReader([out['mcap']], default_typestore=bagio.ros2_typestore()) as reader, \
            bagio.BagWriter(d / 'two_imu_full') as w:
        for k, (_, t_ns, raw) in enumerate(reader.messages()):
            if k >= 500:
                break
            w.write_serialized('/left/imu', bagio.IMU_MSGTYPE, raw, t_ns)
            w.write_serialized('/right/imu', bagio.IMU_MSGTYPE, raw, t_ns)
            w.write('/flag', 'std_msgs/msg/Bool', bagio.make_bool(k % 2 == 0), t_ns)
    out['two_imu'] = d / 'two_imu_full'
    with bagio.BagWriter(d / 'empty_imu') as w:
        w.add_topic('/imu/data_raw', bagio.IMU_MSGTYPE)
    out['empty'] = d / 'empty_imu'
    with bagio.BagWriter(d / 'no_imu') as w:
        w.write('/flag', 'std_msgs/msg/Bool', bagio.make_bool(False), 1)
    out['no_imu'] = d / 'no_imu'
    return out


def _damaged(src, dst, how):
    """A copy of bag ``src`` with its storage file truncated or partly overwritten."""
    if src.is_dir():
        shutil.copytree(src, dst)
        (f,) = [p for p in dst.iterdir() if p.suffix in ('.mcap', '.db3')]
    else:
        shutil.copy(src, dst)
        f = dst
    data = bytearray(f.read_bytes())
    if how == 'truncate':
        data = data[: len(data) // 2]
    else:
        mid = len(data) // 2
        data[mid : mid + 4000] = np.random.default_rng(1).bytes(4000)
    f.write_bytes(bytes(data))
    return dst


def _fails(capsys, argv, message, out=None):
    """main(argv) exits 2 with one 'zupt_replay: error:' line containing ``message``; nothing
    is left next to ``out`` (no output, no staging directory)."""
    before = sorted(out.parent.iterdir()) if out is not None and out.parent.is_dir() else None
    assert main([str(a) for a in argv]) == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith('zupt_replay: error: ') and message in lines[0], lines[0]
    assert 'Traceback' not in captured.err and captured.out == ''
    if before is not None:
        assert sorted(out.parent.iterdir()) == before
    return lines[0]


def _env(repo_root):
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join([str(repo_root), env.get('PYTHONPATH', '')])
    return env


# -- success ----------------------------------------------------------------------------------


def test_replays_the_sample_bag(repo_root, tmp_path, capsys):
    """`zupt_replay BAG --out DIR` writes trajectory.csv, summary.json, summary.csv,
    output_bag/ and report.png into DIR (a normal, not a private, directory); prints one line;
    stderr stays empty (not a terminal: no progress bar); no staging directory is left."""
    out = tmp_path / 'result'
    assert main([str(repo_root / SAMPLE_BAG), '--out', str(out)]) == 0
    captured = capsys.readouterr()
    assert captured.err == ''
    (line,) = captured.out.splitlines()
    assert line.startswith('xio_short_walk: 16334 samples, 41.62 s') and 'samples/s' in line
    assert sorted(p.name for p in out.iterdir()) == [
        'output_bag', 'report.png', 'summary.csv', 'summary.json', 'trajectory.csv']
    assert sorted(p.name for p in tmp_path.iterdir()) == ['result']
    assert out.stat().st_mode & 0o077 == 0o777 & ~_umask() & 0o077
    rows = (out / 'summary.csv').read_text().splitlines()
    assert rows[0] == ','.join(SUMMARY_CSV_COLUMNS) and len(rows) == 2
    assert rows[1].startswith('xio_short_walk,') and rows[1].endswith(',.')


def _umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_runs_as_a_module(repo_root):
    """`python -m zupt_ros.cli.replay_cli --help` works (the console script is the same main)."""
    result = subprocess.run([sys.executable, '-m', 'zupt_ros.cli.replay_cli', '--help'],
                            cwd=repo_root, env=_env(repo_root), capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0 and '--live' in result.stdout and '--jobs' in result.stdout


def test_offline_mode_does_not_import_rclpy(repo_root, bags, tmp_path):
    """rclpy (and any DDS) is loaded only by --live: an offline replay runs without it."""
    code = ('import sys; from zupt_ros.cli.replay_cli import main; '
            f'status = main([{str(bags["mcap"])!r}, "--out", {str(tmp_path / "o")!r}, '
            '"--no-report", "--quiet"]); '
            'print(status, "rclpy" in sys.modules, "rosbags" in sys.modules)')
    result = subprocess.run([sys.executable, '-c', code], cwd=repo_root, env=_env(repo_root),
                            capture_output=True, text=True, timeout=60)
    assert result.stdout.split() == ['0', 'False', 'True'], result.stderr


def test_every_bag_kind_gives_the_same_trajectory(bags, tmp_path, capsys):
    """The same samples in mcap, sqlite3 and ROS 1 storage replay to byte-identical
    trajectory.csv files."""
    csvs = []
    for kind in ('mcap', 'sqlite3', 'ros1'):
        out = tmp_path / kind
        assert main([str(bags[kind]), '--out', str(out), '--no-report']) == 0
        csvs.append((out / 'trajectory.csv').read_bytes())
        assert not (out / 'report.png').exists()
    assert csvs[0] == csvs[1] == csvs[2]
    assert csvs[0].count(b'\n') == N_SMALL + 1
    capsys.readouterr()


def test_many_bags_in_parallel(bags, tmp_path, capsys):
    """Several bags: one subdirectory each (named after the bag, made unique) and one
    summary.csv row per bag; --jobs 2 (a process pool) gives the same files as --jobs 1."""
    inputs = [str(bags['mcap']), str(bags['later']), str(bags['mcap'])]
    serial, pooled = tmp_path / 'serial', tmp_path / 'pooled'
    assert main([*inputs, '--out', str(serial), '--no-report']) == 0
    assert main([*inputs, '--out', str(pooled), '--no-report', '--jobs', '2']) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 6
    names = ['walk_mcap', 'walk_later', 'walk_mcap_2']
    for root in (serial, pooled):
        assert sorted(p.name for p in root.iterdir()) == sorted([*names, 'summary.csv'])
        rows = (root / 'summary.csv').read_text().splitlines()
        assert [r.split(',')[0] for r in rows[1:]] == names
        assert [r.split(',')[-1] for r in rows[1:]] == names
    for name in names:
        assert ((serial / name / 'trajectory.csv').read_bytes()
                == (pooled / name / 'trajectory.csv').read_bytes())
    assert ((serial / 'walk_mcap' / 'trajectory.csv').read_bytes()
            == (serial / 'walk_mcap_2' / 'trajectory.csv').read_bytes())


def test_config_file_is_used(repo_root, bags, tmp_path, capsys):
    """--config FILE.yaml (the node's parameter file layout) sets the navigator's parameters
    and the output rate; the summary echoes them."""
    cfg = tmp_path / 'zupt.yaml'
    cfg.write_text('zupt_node:\n  ros__parameters:\n    zupt:\n      sigma_mps: 0.02\n'
                   '    node:\n      publish_rate_hz: 10.0\n')
    out = tmp_path / 'out'
    assert main([str(bags['mcap']), '--out', str(out), '--config', str(cfg),
                 '--no-report']) == 0
    import json

    s = json.loads((out / 'summary.json').read_text())
    assert s['config']['zupt.sigma_mps'] == 0.02 and s['publish_rate_hz'] == 10.0
    duration = s['duration_s']
    assert s['output_messages']['/zupt_node/stance'] >= 10 * duration
    assert s['output_messages']['/zupt_node/pose'] <= 10 * duration + 2
    capsys.readouterr()


def test_force_replaces_a_previous_output(bags, tmp_path, capsys):
    """An existing --out is an error without --force; with --force a previous zupt_replay
    output is replaced (only once the new one is complete), nothing of the old one remains."""
    out = tmp_path / 'out'
    assert main([str(bags['mcap']), '--out', str(out), '--no-report']) == 0
    capsys.readouterr()
    (out / 'stale.txt').write_text('old')
    _fails(capsys, [bags['mcap'], '--out', out, '--no-report'], f'output exists: {out}', out)
    assert (out / 'stale.txt').exists()
    assert main([str(bags['later']), '--out', str(out), '--no-report', '--force']) == 0
    assert not (out / 'stale.txt').exists()
    assert 'walk_later' in (out / 'summary.csv').read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == ['out']
    capsys.readouterr()


def test_progress_bar():
    """The progress bar draws on its stream when enabled (count, percent, rate) and ends its
    line on close; disabled it writes nothing."""
    import io

    stream = io.StringIO()
    bar = Progress(200, 'walk', stream=stream, enabled=True, min_interval_s=0.0)
    bar(50)
    bar(200)
    bar.close()
    text = stream.getvalue()
    assert '25.0% 50/200 msgs' in text and '100.0% 200/200 msgs' in text and text.endswith('\n')
    quiet = io.StringIO()
    bar = Progress(200, 'walk', stream=quiet, enabled=False)
    bar(100)
    bar.close()
    assert quiet.getvalue() == ''


# -- bad input --------------------------------------------------------------------------------


def test_missing_bag(tmp_path, capsys):
    """A bag path that does not exist."""
    _fails(capsys, [tmp_path / 'nope', '--out', tmp_path / 'o'], 'bag not found', tmp_path / 'o')


def test_topic_choice(bags, tmp_path, capsys):
    """Two Imu topics and no --topic: the error lists both. A --topic that is not in the bag,
    or is not sensor_msgs/msg/Imu, is named. A bag without Imu topic lists what it has."""
    out = tmp_path / 'o'
    line = _fails(capsys, [bags['two_imu'], '--out', out], 'choose one', out)
    assert '/left/imu' in line and '/right/imu' in line
    _fails(capsys, [bags['two_imu'], '--out', out, '--topic', '/imu'],
           "topic '/imu' not in bag", out)
    _fails(capsys, [bags['two_imu'], '--out', out, '--topic', '/flag'],
           "topic '/flag' has type std_msgs/msg/Bool, not sensor_msgs/msg/Imu", out)
    _fails(capsys, [bags['no_imu'], '--out', out], 'no sensor_msgs/msg/Imu topic', out)
    assert main([str(bags['two_imu']), '--out', str(out), '--topic', '/right/imu',
                 '--no-report']) == 0
    assert (out / 'trajectory.csv').read_bytes().count(b'\n') == 501
    capsys.readouterr()


def test_empty_bag(bags, tmp_path, capsys):
    """An Imu topic without messages."""
    _fails(capsys, [bags['empty'], '--out', tmp_path / 'o'], 'has no messages', tmp_path / 'o')


@pytest.mark.parametrize('kind', ['mcap', 'sqlite3', 'ros1'])
def test_truncated_bag(bags, tmp_path, capsys, kind):
    """Half a bag file (mcap, sqlite3 or ROS 1): 'corrupt or truncated', nothing written."""
    src = bags[kind]
    bad = _damaged(src, tmp_path / ('cut.bag' if kind == 'ros1' else 'cut'), 'truncate')
    _fails(capsys, [bad, '--out', tmp_path / 'o'], 'corrupt or truncated', tmp_path / 'o')


@pytest.mark.parametrize('kind', ['mcap', 'sqlite3'])
def test_corrupt_bag(bags, tmp_path, capsys, kind):
    """4000 random bytes in the middle of the storage file: an error naming the bag as corrupt
    (for mcap the reader skips the damaged records silently; the count in the bag's index
    catches it), and nothing written."""
    bad = _damaged(bags[kind], tmp_path / 'garbled', 'corrupt')
    _fails(capsys, [bad, '--out', tmp_path / 'o', '--no-report'], 'corrupt', tmp_path / 'o')


def test_unwritable_out(bags, tmp_path, capsys):
    """--out below a regular file cannot be created (works as root, unlike chmod)."""
    blocker = tmp_path / 'file'
    blocker.write_text('x')
    _fails(capsys, [bags['mcap'], '--out', blocker / 'sub' / 'o'], 'cannot write output')
    assert blocker.read_text() == 'x'


def test_force_never_deletes_foreign_data(bags, tmp_path, capsys):
    """--force refuses to replace a directory that is not a zupt_replay output, or a file."""
    foreign = tmp_path / 'photos'
    foreign.mkdir()
    (foreign / 'cat.jpg').write_text('meow')
    _fails(capsys, [bags['mcap'], '--out', foreign, '--force'], 'not a zupt_replay output')
    assert (foreign / 'cat.jpg').read_text() == 'meow'
    a_file = tmp_path / 'notes.txt'
    a_file.write_text('keep')
    _fails(capsys, [bags['mcap'], '--out', a_file, '--force'], 'is not a directory')
    assert a_file.read_text() == 'keep'


def test_bad_arguments(bags, tmp_path, capsys):
    """No --out; a bad config (unknown key, missing file); bad numbers; options of the other
    mode."""
    _fails(capsys, [bags['mcap']], 'give --out DIR')
    cfg = tmp_path / 'bad.yaml'
    cfg.write_text('zupt:\n  sigma_mpz: 0.01\n')
    _fails(capsys, [bags['mcap'], '--out', tmp_path / 'o', '--config', cfg],
           "unknown configuration key 'zupt.sigma_mpz'")
    _fails(capsys, [bags['mcap'], '--out', tmp_path / 'o', '--config', tmp_path / 'none.yaml'],
           'config file not found')
    _fails(capsys, [bags['mcap'], '--out', tmp_path / 'o', '--jobs', '0'], 'must be >= 1')
    _fails(capsys, [bags['mcap'], '--live', '--out', tmp_path / 'o'],
           '--out does not apply to --live')
    _fails(capsys, [bags['mcap'], bags['mcap'], '--live'], '--live plays exactly one bag')
    _fails(capsys, [bags['mcap'], '--out', tmp_path / 'o', '--live-topic', '/x'],
           '--live-topic applies to --live only')
    assert not (tmp_path / 'o').exists()


# -- interruption -----------------------------------------------------------------------------


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_interrupted_run_leaves_a_marked_staging_directory(repo_root, tmp_path, sig):
    """A replay interrupted (Ctrl-C or SIGTERM) as soon as it started exits 130 with one line,
    does not create --out, and leaves its hidden staging directory holding INCOMPLETE."""
    out = tmp_path / 'out'
    proc = subprocess.Popen(
        [sys.executable, '-m', 'zupt_ros.cli.replay_cli', str(repo_root / SAMPLE_BAG), '--out',
         str(out)], cwd=repo_root, env=_env(repo_root), stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        staging = []
        while not staging and time.monotonic() < deadline and proc.poll() is None:
            staging = [p for p in tmp_path.iterdir() if p.name.startswith('.out.partial-')
                       and (p / INCOMPLETE_MARKER).is_file()]
            time.sleep(0.005)
        assert staging, 'the staging directory never appeared'
        proc.send_signal(sig)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, stderr
    lines = stderr.splitlines()
    assert len(lines) == 1, stderr
    line = lines[0]
    assert line.startswith('zupt_replay: interrupted; partial output left in') and stdout == ''
    assert not out.exists()
    assert (staging[0] / INCOMPLETE_MARKER).is_file()


# -- live -------------------------------------------------------------------------------------


def test_live_publishes_every_message_with_its_stamp(repo_root, rec, tmp_path):
    """--live publishes the bag's Imu messages (bytes unchanged) on --live-topic at --rate x
    real time; a reliable rclpy subscriber in this process receives all of them, in order,
    with the original header stamps and values, paced at about the requested speed. (The
    publisher's history holds all of them, so a subscriber slowed by a busy machine loses
    none.)"""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Imu

    n = 2000
    bag = bagio.write_imu_bag(tmp_path / 'live_bag', rec.t_s[:n] - rec.t_s[0],
                              rec.gyro_rad_s[:n], rec.accel_m_s2[:n],
                              stamp_offset_s=1_700_000_000.0)
    topic = f'/zupt_replay_test_{os.getpid()}/imu'
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('replay_live_listener', context=context)
    got = []
    node.create_subscription(
        Imu, topic, lambda m: got.append((m.header.stamp.sec * 10**9 + m.header.stamp.nanosec,
                                          m.angular_velocity.x, m.linear_acceleration.z,
                                          m.header.frame_id)),
        QoSProfile(depth=n, reliability=ReliabilityPolicy.RELIABLE))
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.05)

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()
    try:
        result = subprocess.run(
            [sys.executable, '-m', 'zupt_ros.cli.replay_cli', str(bag), '--live', '--live-topic',
             topic, '--rate', '10', '--wait-for-subscribers', '1', '--wait-timeout', '30',
             '--queue-depth', str(n)],
            cwd=repo_root, env=_env(repo_root), capture_output=True, text=True, timeout=120)
        deadline = time.monotonic() + 10
        while len(got) < n and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        stop.set()
        spinner.join(timeout=5)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    assert result.returncode == 0, result.stderr
    assert f'published {n} messages from /imu/data_raw on {topic}' in result.stdout
    wall_s = float(result.stdout.split(' in ')[1].split(' s')[0])
    span_s = rec.t_s[n - 1] - rec.t_s[0]
    assert span_s / 10 * 0.95 <= wall_s <= span_s / 10 + 3.0
    assert len(got) == n
    stamps = np.array([g[0] for g in got])
    np.testing.assert_array_equal(stamps, bagio.read_imu_bag(bag).notes['stamp_ns'])
    np.testing.assert_array_equal([g[1] for g in got], rec.gyro_rad_s[:n, 0])
    np.testing.assert_array_equal([g[2] for g in got], rec.accel_m_s2[:n, 2])
    assert {g[3] for g in got} == {'imu_link'}


def test_live_reports_a_missing_subscriber(bags, repo_root):
    """--wait-for-subscribers with nobody listening gives up after --wait-timeout: exit 2."""
    result = subprocess.run(
        [sys.executable, '-m', 'zupt_ros.cli.replay_cli', str(bags['mcap']), '--live',
         '--live-topic', f'/nobody_{os.getpid()}/imu', '--wait-for-subscribers', '1',
         '--wait-timeout', '0.5'], cwd=repo_root, env=_env(repo_root), capture_output=True,
        text=True, timeout=60)
    assert result.returncode == 2
    (line,) = result.stderr.splitlines()
    assert line.startswith('zupt_replay: error: no 1 subscriber(s) on /nobody_')


def test_summary_csv_row_matches_summary_json(bags, tmp_path, capsys):
    """summary.csv values are those of each summary.json (dotted names index into it)."""
    import csv
    import json

    out = tmp_path / 'o'
    assert main([str(bags['mcap']), str(bags['later']), '--out', str(out), '--no-report']) == 0
    with open(out / SUMMARY_CSV_NAME) as fh:
        rows = list(csv.DictReader(fh))
    for row in rows:
        s = json.loads((out / row['output_dir'] / 'summary.json').read_text())
        assert int(row['samples']) == s['samples']
        assert float(row['loop_closure_m.horizontal']) == pytest.approx(
            s['loop_closure_m']['horizontal'], rel=1e-8)
        assert float(row['final_sigma_m.filter.perp']) == pytest.approx(
            s['final_sigma_m']['filter']['perp'], rel=1e-8)
        assert row['topic'] == s['topic'] == '/imu/data_raw'
    assert set(replay.SUMMARY_KEYS) <= set(s)
    capsys.readouterr()


SUMMARY_CSV_NAME = 'summary.csv'


def test_a_bag_nothing_can_be_navigated_from_exits_2(tmp_path, capsys):
    """Every sample at full scale, or one message only: one line, exit 2, nothing written."""
    stamps = 10**9 + np.arange(400, dtype=np.int64) * 2_500_000
    sat = bagio.write_imu_messages(tmp_path / 'sat', stamps, np.full((400, 3), 40.0),
                                   np.tile([0.0, 0.0, 9.81], (400, 1)))
    _fails(capsys, [sat, '--out', tmp_path / 'o'], 'full scale', tmp_path / 'o')
    one = bagio.write_imu_messages(tmp_path / 'one', stamps[:1], np.zeros((1, 3)),
                                   [[0.0, 0.0, 9.81]])
    _fails(capsys, [one, '--out', tmp_path / 'o'], 'cannot infer the sample rate',
           tmp_path / 'o')


@pytest.mark.parametrize('text, message', [
    (b'zupt_node:\n  ros__parameters:\n    x: \xff\n', 'not UTF-8 text'),
    (b'zupt_node:\n  ros__parameters:\n', 'ros__parameters must be a mapping'),
    (b'zupt_node:\n  ros__parameters: 7\n', 'ros__parameters must be a mapping'),
    (b'filter:\n  states: ' + b'9' * 400 + b'\n', 'does not fit a 64-bit integer'),
    (b'a: &a [1]\nb: [*a, *a]\n', 'anchors and aliases'),
    (b'node:\n  world_frame: ""\n', "node.world_frame = '' must be a non-empty"),
    (b'3\n', 'must be a mapping'),
])
def test_bad_config_file_is_one_line_naming_it(bags, tmp_path, capsys, text, message):
    """--config uses NavConfig.from_yaml's rules (the node's too): one line, exit 2."""
    cfg = tmp_path / 'c.yaml'
    cfg.write_bytes(text)
    line = _fails(capsys, [bags['mcap'], '--out', tmp_path / 'o', '--config', cfg], message,
                  out=tmp_path / 'o')
    assert f'bad config {cfg}: ' in line


# -- output safety: claim, per-bag status, stale partials -------------------------------------


def _replay_proc(repo_root, *args):
    return subprocess.Popen([sys.executable, '-m', 'zupt_ros.cli.replay_cli', *map(str, args)],
                            cwd=repo_root, env=_env(repo_root), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _text_or_empty(path):
    try:
        return path.read_text()
    except OSError:  # not there (yet, or any more)
        return ''


def _wait_for_staging(proc, parent, name='out'):
    """The staging directories of a running replay into parent/name (holding INCOMPLETE, its
    pid written: the marker is created, then written, so an empty one is still being made)."""
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        staging = [p for p in parent.iterdir() if p.name.startswith(f'.{name}.partial-')
                   and 'pid ' in _text_or_empty(p / INCOMPLETE_MARKER)]
        if staging:
            return staging
        time.sleep(0.005)
    raise AssertionError('the staging directory never appeared')


def test_concurrent_replays_into_one_out_second_exits_2(repo_root, tmp_path):
    """Two real processes into the same --out: while the first holds the claim, the second
    exits 2 with one line naming the first's pid and touches nothing; the first completes
    (exit 0) with all its bags."""
    out = tmp_path / 'out'
    sample = repo_root / SAMPLE_BAG
    first = _replay_proc(repo_root, *[sample] * 6, '--out', out, '--no-report')
    try:
        _wait_for_staging(first, tmp_path)
        second = _replay_proc(repo_root, sample, '--out', out, '--no-report', '--force')
        out2, err2 = second.communicate(timeout=120)
        assert first.poll() is None, 'the first run ended before the second was refused'
        stdout, stderr = first.communicate(timeout=300)
    finally:
        for p in (first,):
            if p.poll() is None:
                p.kill()
    assert second.returncode == 2, err2
    lines = err2.splitlines()
    assert len(lines) == 1 and out2 == ''
    assert lines[0].startswith(f'zupt_replay: error: output {out} is being written by another '
                               f'zupt_replay run (pid {first.pid})')
    assert first.returncode == 0, stderr
    rows = (out / 'summary.csv').read_text().splitlines()
    assert len(rows) == 7 and all(',ok,' in r for r in rows[1:])
    assert [p.name for p in tmp_path.iterdir()] == ['out']  # no lock, no staging left


@pytest.mark.parametrize('jobs', ['1', '2'])
def test_one_bad_bag_among_good_ones_keeps_the_good_outputs(bags, tmp_path, capsys, jobs):
    """A truncated bag (refused by the pre-check) and a garbled one (fails while replaying)
    among good ones: each good bag's output is kept and equals a run of it alone, each bad bag
    is one stderr line and a summary.csv row with status failed and its error, exit 1."""
    import csv

    cut = _damaged(bags['mcap'], tmp_path / 'cut', 'truncate')
    garbled = _damaged(bags['mcap'], tmp_path / 'garbled', 'corrupt')
    out, alone = tmp_path / 'out', tmp_path / 'alone'
    assert main([str(bags['mcap']), '--out', str(alone), '--no-report']) == 0
    capsys.readouterr()
    argv = [bags['mcap'], cut, bags['later'], garbled]
    assert main([*map(str, argv), '--out', str(out), '--no-report', '--jobs', jobs]) == 1
    captured = capsys.readouterr()
    assert 'Traceback' not in captured.err
    err_lines = captured.err.splitlines()
    assert len(err_lines) == 3, captured.err
    assert err_lines[0].startswith(f'zupt_replay: error: {cut}: ') and 'corrupt' in err_lines[0]
    assert err_lines[1].startswith(f'zupt_replay: error: {garbled}: ') \
        and 'corrupt' in err_lines[1]
    assert err_lines[2].startswith('zupt_replay: 2 of 4 bags failed')
    assert len(captured.out.splitlines()) == 2
    with open(out / 'summary.csv') as fh:
        rows = list(csv.DictReader(fh))
    assert [(r['name'], r['status']) for r in rows] == [
        ('walk_mcap', 'ok'), ('cut', 'failed'), ('walk_later', 'ok'), ('garbled', 'failed')]
    assert rows[1]['error'] and rows[3]['error'] and not rows[0]['error']
    assert rows[1]['bag'] == str(cut) and rows[1]['output_dir'] == ''
    assert sorted(p.name for p in out.iterdir()) == ['summary.csv', 'walk_later', 'walk_mcap']
    assert ((out / 'walk_mcap' / 'trajectory.csv').read_bytes()
            == (alone / 'trajectory.csv').read_bytes())


def test_only_bad_bags_is_exit_2_and_nothing_written(bags, tmp_path, capsys):
    cut = _damaged(bags['mcap'], tmp_path / 'cut', 'truncate')
    out = tmp_path / 'out'
    assert main([str(cut), str(bags['empty']), '--out', str(out), '--jobs', '2']) == 2
    err = capsys.readouterr().err.splitlines()
    assert err[-1] == 'zupt_replay: error: no bag could be replayed (2 failed); nothing written'
    assert sorted(p.name for p in tmp_path.iterdir()) == ['cut']


def test_next_run_removes_previous_outputs_left_by_an_interrupted_replacement(bags, tmp_path,
                                                                             capsys):
    """``--force`` moves the previous output aside (``.out.old-*``) and deletes it; a run
    stopped while deleting leaves it: the next run into the same --out removes it and says so
    on one line. Stopped between the two renames (no --out): the previous output is moved
    back (then --out exists, as before that run). Another output's leftovers stay."""
    out = tmp_path / 'out'
    assert main([str(bags['mcap']), '--out', str(out), '--no-report']) == 0
    capsys.readouterr()
    # The state after `commit` was stopped in its rmtree: a complete previous output aside.
    left = tmp_path / '.out.old-k3j2'
    shutil.copytree(out, left / 'previous')
    (tmp_path / '.out.old-empty').mkdir()  # stopped right after making the directory
    other = tmp_path / '.other.old-x'
    shutil.copytree(out, other / 'previous')
    size_mb = sum(f.stat().st_size for f in left.rglob('*') if f.is_file()) / 1e6
    assert main([str(bags['later']), '--out', str(out), '--no-report', '--force']) == 0
    err = capsys.readouterr().err.splitlines()
    assert err == [f'zupt_replay: removed 2 previous output(s) of {out} left by an interrupted '
                   f'replacement ({size_mb:.1f} MB): .out.old-empty, .out.old-k3j2']
    assert sorted(p.name for p in tmp_path.iterdir()) == ['.other.old-x', 'out']
    later = (out / 'summary.csv').read_text()
    # Stopped between the renames: --out gone, the previous output only in .out.old-*.
    aside = tmp_path / '.out.old-r'
    aside.mkdir()
    os.rename(out, aside / 'previous')
    assert main([str(bags['mcap']), '--out', str(out), '--no-report']) == 2
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith(f'zupt_replay: removed 1 previous output(s) of {out} left by an '
                             'interrupted replacement (')
    assert err[0].endswith(f'; moved .out.old-r/previous back to {out}')
    assert err[1] == f'zupt_replay: error: output exists: {out} (use --force to replace it)'
    assert len(err) == 2 and (out / 'summary.csv').read_text() == later
    assert sorted(p.name for p in tmp_path.iterdir()) == ['.other.old-x', 'out']


@pytest.mark.parametrize('sig', [signal.SIGTERM, signal.SIGKILL])
def test_next_run_removes_stale_partials_of_interrupted_runs(repo_root, bags, tmp_path, sig):
    """A replay stopped by SIGTERM (exit 130, says where its partial is) or SIGKILL (no
    chance to say anything) leaves a staging directory recording its pid; the next run into
    the same --out removes it, says so on one line, and writes the output. Another output's
    partial is left alone."""
    out = tmp_path / 'out'
    other = tmp_path / '.other.partial-x'
    other.mkdir()
    (other / INCOMPLETE_MARKER).write_text('pid 1\n')
    proc = _replay_proc(repo_root, repo_root / SAMPLE_BAG, '--out', out)
    try:
        (staging,) = _wait_for_staging(proc, tmp_path)
        assert f'pid {proc.pid}' in (staging / INCOMPLETE_MARKER).read_text()
        proc.send_signal(sig)
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    if sig == signal.SIGTERM:
        assert proc.returncode == 130
        assert f'partial output left in {staging}' in stderr
        assert 'the next run into the same --out removes it' in stderr
    else:
        assert proc.returncode == -signal.SIGKILL
    assert staging.is_dir() and not out.exists()
    rerun = _replay_proc(repo_root, bags['mcap'], '--out', out, '--no-report')
    stdout, stderr = rerun.communicate(timeout=120)
    assert rerun.returncode == 0, stderr
    lines = stderr.splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith(f'zupt_replay: removed 1 stale partial output(s) of interrupted '
                               f'runs into {out} (') and staging.name in lines[0]
    assert not staging.exists() and (out / 'summary.csv').is_file()
    assert (other / INCOMPLETE_MARKER).is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ['.other.partial-x', 'out']
