"""Specification of ``zupt_import`` (zupt_ros.cli.import_cli), run as
``python -m zupt_ros.cli.import_cli``
in a subprocess on the real recordings of test/data (the first seconds of each file), plus the
sample bag shipped in data/xio_short_walk/.

Success: one summary line on stdout, exit 0, a bag that read_imu_bag reads back to exactly the
samples the dataset loader gives. Failure: exit 2, one line on stderr, no traceback, no output
left behind.
"""

import os
import subprocess
import sys

import numpy as np
import pytest
import yaml
from scipy.io import savemat

from zupt_ros.cli.import_cli import FIRST_STAMP_S, main
from zupt_ros.io.bagio import list_topics, read_imu_bag
from zupt_ros.io.datasets import load_koroglu_gcp, load_preset


def _run(repo_root, *args):
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join([str(repo_root), env.get('PYTHONPATH', '')])
    return subprocess.run(
        [sys.executable, '-m', 'zupt_ros.cli.import_cli', *map(str, args)],
        cwd=repo_root, env=env, capture_output=True, text=True, timeout=120,
    )


def _ok(result):
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert len(lines) == 1 and result.stderr == ''
    return lines[0]


def _fails(result, message):
    assert result.returncode == 2, (result.stdout, result.stderr)
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith('zupt_import: error: ') and message in lines[0], lines[0]
    assert 'Traceback' not in result.stderr and result.stdout == ''


def test_xio_preset_end_to_end(repo_root, data_dir, tmp_path):
    """The x-io short walk excerpt becomes a compressed mcap bag of 7056 Imu messages (7149
    rows less 93 duplicates); the summary line says so; values equal the dataset loader's
    exactly; the file's times start at 0, so the stamps are those times + 1 s."""
    src = data_dir / 'xio-gait-tracking' / 'short_walk.csv'
    out = tmp_path / 'walk_bag'
    line = _ok(_run(repo_root, src, '--preset', 'xio', '--out', out, '--compress'))
    assert '7056 samples' in line and '18.00 s' in line and '398.3 Hz' in line
    assert 'dropped 93 duplicate' in line
    rec = read_imu_bag(out)
    ref = load_preset('xio', src)
    assert 'stamps = file time + 1 s' in line
    np.testing.assert_allclose(rec.t_s, ref.t_s + 1.0, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(rec.gyro_rad_s, ref.gyro_rad_s)
    np.testing.assert_array_equal(rec.accel_m_s2, ref.accel_m_s2)
    assert rec.notes['frame_id'] == 'imu_link' and rec.notes['topic'] == '/imu/data_raw'
    assert sorted(p.name for p in tmp_path.iterdir()) == ['walk_bag']  # no staging left over


def test_other_presets_storages_and_ros1_output(repo_root, data_dir, tmp_path):
    """OpenShoe into sqlite3 with a custom topic/frame, gaitmap right foot, Koroglu into a
    ROS 1 .bag: each reads back with the loader's sample count and values."""
    openshoe = data_dir / 'openshoe-820hz' / 'OpenShoeDataSet.txt'
    _ok(_run(repo_root, openshoe, '--preset', 'openshoe', '--out', tmp_path / 'os',
             '--storage', 'sqlite3', '--topic', '/foot/imu', '--frame-id', 'foot'))
    rec = read_imu_bag(tmp_path / 'os')
    assert len(rec) == 4510 and rec.notes['storage'] == 'sqlite3'
    assert rec.notes['topic'] == '/foot/imu' and rec.notes['frame_id'] == 'foot'
    gaitmap = data_dir / 'gaitmap' / 'imu_sample.csv'
    _ok(_run(repo_root, gaitmap, '--preset', 'gaitmap', '--foot', 'right', '--out',
             tmp_path / 'gm'))
    np.testing.assert_array_equal(read_imu_bag(tmp_path / 'gm').gyro_rad_s,
                                  load_preset('gaitmap', gaitmap, foot='right').gyro_rad_s)
    koroglu = data_dir / 'koroglu-gcp' / 'own' / 'SensorConnectData_34.csv'
    line = _ok(_run(repo_root, koroglu, '--preset', 'koroglu', '--out', tmp_path / 'k34.bag'))
    assert '(ros1)' in line and '1300 samples' in line
    rec = read_imu_bag(tmp_path / 'k34.bag')
    assert rec.notes['storage'] == 'ros1' and len(rec) == 1300


def test_a_file_starting_at_time_zero_gets_a_first_stamp_of_1_s(repo_root, data_dir, tmp_path):
    """OpenShoe's times are i / 820 Hz, starting at 0: ROS reads a zero stamp as "not set" and
    zupt_node rejects it, so the bag's stamps are the file's times + 1 s (said in the summary);
    an explicit --stamp-offset-s that leaves the first stamp at 0 is refused in one line."""
    openshoe = data_dir / 'openshoe-820hz' / 'OpenShoeDataSet.txt'
    line = _ok(_run(repo_root, openshoe, '--preset', 'openshoe', '--out', tmp_path / 'os'))
    assert 'stamps = file time + 1 s' in line
    ref = load_preset('openshoe', openshoe)
    assert ref.t_s[0] == 0.0
    stamp_ns = np.asarray(read_imu_bag(tmp_path / 'os').notes['stamp_ns'], dtype=np.int64)
    assert stamp_ns[0] == 10**9
    np.testing.assert_allclose((stamp_ns - 10**9) * 1e-9, ref.t_s, rtol=0, atol=1e-9)
    bad = _run(repo_root, openshoe, '--preset', 'openshoe', '--out', tmp_path / 'os0',
               '--stamp-offset-s', '0')
    assert bad.returncode == 2 and bad.stdout == ''
    assert bad.stderr.count('\n') == 1 and 'zupt_node rejects it' in bad.stderr
    assert not (tmp_path / 'os0').exists()


def test_generic_columns_by_name_and_by_index_with_a_rate(repo_root, data_dir, tmp_path):
    """Without a preset the layout comes from the options: header names with a time column, or
    indices with --rate-hz for a headerless file."""
    xio = data_dir / 'xio-gait-tracking' / 'short_walk.csv'
    _ok(_run(repo_root, xio, '--out', tmp_path / 'named', '--time-column', 'Time (s)',
             '--gyro-columns', 'Gyroscope X (deg/s),Gyroscope Y (deg/s),Gyroscope Z (deg/s)',
             '--accel-columns', '4,5,6', '--gyro-units', 'deg/s', '--accel-units', 'g'))
    np.testing.assert_array_equal(read_imu_bag(tmp_path / 'named').accel_m_s2,
                                  load_preset('xio', xio).accel_m_s2)
    openshoe = data_dir / 'openshoe-820hz' / 'OpenShoeDataSet.txt'
    line = _ok(_run(repo_root, openshoe, '--out', tmp_path / 'idx', '--gyro-columns', '3,4,5',
                    '--accel-columns', '0,1,2', '--gyro-units', 'rad/s', '--accel-units',
                    'm/s2', '--rate-hz', '820'))
    assert '4510 samples' in line and '820.0 Hz' in line


def test_mat_input_with_imu_data_and_timestamps(repo_root, data_dir, tmp_path):
    """A Koroglu-style .mat (imu_data N x 6 in m/s^2 and rad/s, timestamps) imports directly."""
    src = load_preset('koroglu', data_dir / 'koroglu-gcp/own/SensorConnectData_35.csv')
    mat = tmp_path / 'walk_LLIO.mat'
    savemat(mat, {'imu_data': np.column_stack([src.accel_m_s2, src.gyro_rad_s]),
                  'timestamps': src.t_s})
    _ok(_run(repo_root, mat, '--out', tmp_path / 'mat_bag'))
    rec = read_imu_bag(tmp_path / 'mat_bag')
    np.testing.assert_array_equal(rec.gyro_rad_s, src.gyro_rad_s)
    # the loader's times start at 0: the stamps are those times + 1 s
    assert src.t_s[0] == 0.0
    np.testing.assert_allclose(rec.t_s, src.t_s + 1.0, rtol=0, atol=1e-9)


def test_existing_output_is_kept_unless_force(repo_root, data_dir, tmp_path):
    """A second import to the same --out fails and leaves the first bag intact; --force
    replaces it; --force never deletes something that is not a bag."""
    koroglu = data_dir / 'koroglu-gcp' / 'own' / 'SensorConnectData_34.csv'
    xio = data_dir / 'xio-gait-tracking' / 'short_walk.csv'
    out = tmp_path / 'bag'
    _ok(_run(repo_root, koroglu, '--preset', 'koroglu', '--out', out))
    _fails(_run(repo_root, xio, '--preset', 'xio', '--out', out), 'use --force')
    assert len(read_imu_bag(out)) == 1300
    _ok(_run(repo_root, xio, '--preset', 'xio', '--out', out, '--force'))
    assert len(read_imu_bag(out)) == 7056
    precious = tmp_path / 'precious'
    precious.mkdir()
    (precious / 'thesis.txt').write_text('do not delete')
    _fails(_run(repo_root, xio, '--preset', 'xio', '--out', precious, '--force'),
           'it is not a bag')
    assert (precious / 'thesis.txt').read_text() == 'do not delete'


BAD_INPUTS = {
    'missing input': (['{tmp}/nope.csv', '--preset', 'xio'], 'input file not found'),
    'bad column name': (['{xio}', '--time-column', '0', '--gyro-columns', 'gx,gy,gz',
                         '--accel-columns', '4,5,6', '--gyro-units', 'deg/s',
                         '--accel-units', 'g'], "column 'gx' not found"),
    'two columns': (['{xio}', '--gyro-columns', '1,2'], 'expected 3 comma-separated columns'),
    'index out of range': (['{xio}', '--time-column', '0', '--gyro-columns', '1,2,3',
                            '--accel-columns', '4,5,17', '--gyro-units', 'deg/s',
                            '--accel-units', 'g'], 'column index 17 out of range'),
    'accel in g declared m/s2': (['{xio}', '--time-column', '0', '--gyro-columns', '1,2,3',
                                  '--accel-columns', '4,5,6', '--gyro-units', 'deg/s',
                                  '--accel-units', 'm/s2'], 'looks like it is in g'),
    'gyro in deg/s declared rad/s': (['{xio}', '--time-column', '0', '--gyro-columns', '1,2,3',
                                      '--accel-columns', '4,5,6', '--gyro-units', 'rad/s',
                                      '--accel-units', 'g'], 'looks like it is in deg/s'),
    'no units without preset': (['{xio}', '--time-column', '0', '--gyro-columns', '1,2,3',
                                 '--accel-columns', '4,5,6'], 'without --preset give'),
    'no time and no rate': (['{xio}', '--gyro-columns', '1,2,3', '--accel-columns', '4,5,6',
                             '--gyro-units', 'deg/s', '--accel-units', 'g'],
                            'give --time-column or --rate-hz'),
    'preset plus columns': (['{xio}', '--preset', 'xio', '--gyro-columns', '1,2,3'],
                            'drop --gyro-columns'),
    'gaitmap without foot': (['{gaitmap}', '--preset', 'gaitmap'], 'give --foot left'),
    'unknown preset': (['{xio}', '--preset', 'vicon'], "invalid choice: 'vicon'"),
    'out dir missing': (['{xio}', '--preset', 'xio', '--out', '{tmp}/no/such/dir/bag'],
                        'output directory does not exist'),
    'out parent is a file': (['{xio}', '--preset', 'xio', '--out', '{xio}/bag'],
                             'output directory does not exist'),
    'storage with ros1': (['{xio}', '--preset', 'xio', '--out', '{tmp}/x.bag', '--storage',
                           'mcap'], '--storage applies to ROS 2'),
    'negative rate': (['{openshoe}', '--preset', 'openshoe', '--rate-hz', '-5'],
                      'must be a positive number'),
    'binary input': (['{mcap}', '--time-column', '0', '--gyro-columns', '1,2,3',
                      '--accel-columns', '4,5,6', '--gyro-units', 'deg/s',
                      '--accel-units', 'g'], 'not a text file'),
}


@pytest.mark.parametrize('case', list(BAD_INPUTS))
def test_bad_input_exits_2_with_one_line_and_writes_nothing(repo_root, data_dir, tmp_path,
                                                            case):
    """Each bad input or option gives exit status 2 and one 'zupt_import: error:' line on
    stderr naming the problem, and leaves nothing in the output directory."""
    args, message = BAD_INPUTS[case]
    paths = {
        'tmp': tmp_path,
        'xio': data_dir / 'xio-gait-tracking' / 'short_walk.csv',
        'gaitmap': data_dir / 'gaitmap' / 'imu_sample.csv',
        'openshoe': data_dir / 'openshoe-820hz' / 'OpenShoeDataSet.txt',
        'mcap': repo_root / 'data' / 'xio_short_walk' / 'bag' / 'bag.mcap',
    }
    args = [a.format(**paths) for a in args]
    if '--out' not in args:
        args += ['--out', str(tmp_path / 'out_bag')]
    _fails(_run(repo_root, *args), message)
    assert list(tmp_path.iterdir()) == []


def test_main_returns_the_exit_status_in_process(data_dir, tmp_path, capsys):
    """main(argv) returns 0 or 2 instead of exiting, for use from other tools."""
    xio = data_dir / 'xio-gait-tracking' / 'short_walk.csv'
    assert main([str(xio), '--preset', 'xio', '--out', str(tmp_path / 'b')]) == 0
    assert main([str(xio), '--preset', 'xio', '--out', str(tmp_path / 'b')]) == 2
    captured = capsys.readouterr()
    assert captured.out.count('\n') == 1 and captured.err.count('\n') == 1


def test_shipped_sample_bag_is_the_converted_short_walk(repo_root, data_dir):
    """data/xio_short_walk/bag: a compressed mcap bag (< 3 MB) with one Imu topic holding the
    16334 samples of short_walk.csv (16539 rows less 205 duplicates, as its metadata records),
    the first 18 s exactly as the xio preset loads the test/data excerpt, next to the MIT
    licence and a README naming the source commit."""
    sample = repo_root / 'data' / 'xio_short_walk'
    bag = sample / 'bag'
    assert sum(p.stat().st_size for p in sample.rglob('*') if p.is_file()) < 3_000_000
    assert list_topics(bag) == {'/imu/data_raw': 'sensor_msgs/msg/Imu'}
    rec = read_imu_bag(bag)
    assert len(rec) == 16539 - 205 and rec.notes['storage'] == 'mcap'
    metadata = yaml.safe_load((bag / 'metadata.yaml').read_text())
    custom = metadata['rosbag2_bagfile_information']['custom_data']
    assert custom['zupt_import.dropped_duplicates'] == '205'
    ref = load_preset('xio', data_dir / 'xio-gait-tracking' / 'short_walk.csv')
    n = len(ref)
    # the shipped stamps are the CSV's device times + 1695600000 s (a valid, non-zero ROS time)
    stamp_ns = np.asarray(rec.notes['stamp_ns'], dtype=np.int64) - 1_695_600_000 * 10**9
    np.testing.assert_allclose(stamp_ns[:n] * 1e-9, ref.t_s, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(rec.gyro_rad_s[:n], ref.gyro_rad_s)
    np.testing.assert_array_equal(rec.accel_m_s2[:n], ref.accel_m_s2)
    licence = (sample / 'LICENSE').read_text()
    assert 'MIT License' in licence and 'Copyright (c) 2022 x-io Technologies' in licence
    readme = (sample / 'README.md').read_text()
    assert 'ac0dbf6271d1ceb3d6ea90cec09976ec4bd9dc76' in readme and 'closed loop' in readme.lower()


def test_shipped_running_trial_bag_matches_its_footprint_truth(data_dir):
    """test/data/koroglu-running: run 51 as a compressed mcap bag of 7700 Imu messages at 200 Hz
    (stamps = .mat times + 1757203200 s), with its 42 footprints (~91 m of path); each
    footprint's IMU index points at its time stamp (to the ns rounding of the bag), and the
    pitch gyro saturates near 8.7-8.9 rad/s on ~8 % of the samples, as documented."""
    folder = data_dir / 'koroglu-running'
    bag = folder / 'SensorConnectData_51_bag'
    assert list_topics(bag) == {'/imu/data_raw': 'sensor_msgs/msg/Imu'}
    rec = read_imu_bag(bag)
    assert len(rec) == 7700 and rec.rate_hz == pytest.approx(200.0, abs=0.01)
    t_s = (np.asarray(rec.notes['stamp_ns'], dtype=np.int64) - 1_757_203_200 * 10**9) * 1e-9
    gcp = load_koroglu_gcp(folder / 'SensorConnectData_51_strideIndex_timestamp_gcpX_gcpY.csv')
    assert len(gcp.xy_m) == 42
    np.testing.assert_allclose(t_s[gcp.imu_index], gcp.t_s, rtol=0, atol=1e-9)
    path_m = np.sum(np.linalg.norm(np.diff(gcp.xy_m, axis=0), axis=1))
    assert path_m == pytest.approx(90.8, abs=0.1)
    saturated = (np.abs(rec.gyro_rad_s) > 8.5).any(axis=1).mean()
    assert saturated == pytest.approx(0.08, abs=0.015)
    assert np.abs(rec.gyro_rad_s).max() < 9.0


def test_shipped_umn_right_foot_bag_and_its_decimated_reference(data_dir):
    """test/data/umn-dual-foot-mocap: the right foot's 7201 samples as a bag at exactly 60 Hz
    (stamp of sample i = 1746921600 s + i / 60 s, rounded to the ns), and the motion-capture
    reference at every 6th sample (10 Hz, 1201 rows, m): ~74 m of horizontal path."""
    folder = data_dir / 'umn-dual-foot-mocap'
    rec = read_imu_bag(folder / 'imuMeasRight_bag')
    assert len(rec) == 7201 and rec.notes['frame_id'] == 'right_foot_imu'
    stamp_ns = np.asarray(rec.notes['stamp_ns'], dtype=np.int64) - 1_746_921_600 * 10**9
    np.testing.assert_array_equal(stamp_ns, np.rint(np.arange(7201) * 1e9 / 60.0))
    truth = np.loadtxt(folder / 'positionGtRight_10hz.csv', delimiter=',', skiprows=1)
    np.testing.assert_array_equal(truth[:, 0], np.arange(0, 7201, 6))
    path_m = np.sum(np.linalg.norm(np.diff(truth[:, 1:3], axis=0), axis=1))
    assert 65.0 < path_m < 80.0


def test_every_test_data_folder_has_its_licence_and_provenance(data_dir):
    """Each dataset folder in test/data keeps the source's LICENSE and a PROVENANCE.md naming
    the source repository and the command that made its files."""
    folders = sorted(p for p in data_dir.iterdir() if p.is_dir())
    assert len(folders) == 6
    for folder in folders:
        assert (folder / 'LICENSE').stat().st_size > 500, folder.name
        provenance = (folder / 'PROVENANCE.md').read_text()
        assert 'https://github.com/' in provenance and 'commit' in provenance, folder.name
        assert 'head -n' in provenance or 'zupt_import' in provenance, folder.name


# -- time units, interruption, streaming -------------------------------------------------------
def _log_csv(path, rows, step_s=0.005, time_scale=1.0, seed=0):
    """A headerless 7-column log (t, gyro rad/s, accel m/s^2) of a walking-like foot."""
    rng = np.random.default_rng(seed)
    moving = np.arange(rows) % 100 >= 50
    gyro = rng.normal(0.0, 0.01, (rows, 3)) + moving[:, None] * rng.normal(0.0, 3.0, (rows, 3))
    accel = (np.array([0.0, 0.0, 9.81]) + rng.normal(0.0, 0.02, (rows, 3))
             + moving[:, None] * rng.normal(0.0, 8.0, (rows, 3)))
    t = np.arange(rows) * step_s * time_scale
    np.savetxt(path, np.column_stack([t, gyro, accel]), fmt='%.9g', delimiter=',')
    return path


GENERIC = ('--time-column', '0', '--gyro-columns', '1,2,3', '--accel-columns', '4,5,6',
           '--gyro-units', 'rad/s', '--accel-units', 'm/s2')


def test_millisecond_stamps_declared_as_seconds_are_refused_naming_the_unit(repo_root,
                                                                            tmp_path):
    """200 Hz stamps in ms read as s give 0.2 Hz: exit 2, one line naming milliseconds and the
    option to use; with --time-units ms the same file imports at 200 Hz."""
    src = _log_csv(tmp_path / 'log.csv', 2000, time_scale=1e3)
    out = tmp_path / 'bag'
    _fails(_run(repo_root, src, '--out', out, *GENERIC),
           'the stamps look like milliseconds (200 Hz): use time units ms (--time-units ms)')
    assert sorted(p.name for p in tmp_path.iterdir()) == ['log.csv']
    line = _ok(_run(repo_root, src, '--out', out, *GENERIC, '--time-units', 'ms'))
    assert '2000 samples' in line and '200.0 Hz' in line


@pytest.fixture(scope='module')
def big_csv(tmp_path_factory):
    return _log_csv(tmp_path_factory.mktemp('big') / 'big.csv', 800_000)


@pytest.mark.parametrize('sig', ['SIGINT', 'SIGTERM'])
def test_interrupt_is_one_line_exit_130_and_leaves_no_bag(repo_root, tmp_path, big_csv, sig):
    """Ctrl-C (or SIGTERM) while a big CSV is being converted: one line, exit 130, neither
    --out nor the hidden staging bag is left."""
    import signal
    import time

    src = big_csv
    out = tmp_path / 'bag'
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join([str(repo_root), env.get('PYTHONPATH', '')])
    proc = subprocess.Popen([sys.executable, '-m', 'zupt_ros.cli.import_cli', str(src),
                             '--out', str(out), *GENERIC], cwd=repo_root, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        staged = []
        while not staged and proc.poll() is None and time.monotonic() < deadline:
            staged = [p for p in tmp_path.glob('.zupt_import-*/bag/*') if p.stat().st_size]
            time.sleep(0.01)
        assert staged, 'the staged bag never started'
        proc.send_signal(getattr(signal, sig))
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, stderr
    assert stderr.splitlines() == ['zupt_import: interrupted; no bag written (--out untouched)']
    assert stdout == ''
    assert list(tmp_path.iterdir()) == []


def test_streamed_generic_import_equals_the_dataset_loader(repo_root, tmp_path):
    """A generic CSV of 200,000 rows (several stream blocks, with a duplicate row and a bad
    row) gives a bag holding exactly load_csv's samples, and the summary counts them."""
    from zupt_ros.io.datasets import load_csv

    src = _log_csv(tmp_path / 'log.csv', 200_000)
    lines = src.read_text().splitlines()
    lines[70_000] = lines[69_999]
    lines[140_000] = 'x,' + lines[140_000].split(',', 1)[1]
    src.write_text('\n'.join(lines) + '\n')
    out = tmp_path / 'bag'
    line = _ok(_run(repo_root, src, '--out', out, *GENERIC))
    assert '199998 samples' in line and '200.0 Hz' in line
    assert ("dropped 1 duplicate/non-increasing stamps, 0 outlier stamps (off the time line), "
            "0 before a time jump's confirmation and 1 non-finite rows; 0 time jump(s)") in line
    ref = load_csv(src, time_column=0, gyro_columns=[1, 2, 3], accel_columns=[4, 5, 6],
                   gyro_units='rad/s', accel_units='m/s2')
    rec = read_imu_bag(out)
    assert ref.t_s[0] == 0.0  # a file starting at t = 0: stamps = file time + FIRST_STAMP_S
    np.testing.assert_allclose(rec.t_s, ref.t_s + FIRST_STAMP_S, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(rec.gyro_rad_s, ref.gyro_rad_s)
    np.testing.assert_array_equal(rec.accel_m_s2, ref.accel_m_s2)


def _shifted_log(path, rows, edit):
    """`_log_csv` (200 Hz) with its time column changed by ``edit(t)`` (in place)."""
    _log_csv(path, rows)
    data = np.loadtxt(path, delimiter=',')
    edit(data[:, 0])
    np.savetxt(path, data, fmt='%.9g', delimiter=',')
    return data


def test_time_stamps_follow_the_input_gate_an_outlier_alone_a_jump_counted(repo_root, tmp_path):
    """The input gate's time rules (as zupt_node and zupt_replay apply them): one stamp
    1000 s in the future mid-file is dropped alone (the file is not refused); a jump forward
    that stays (a gap) is kept and counted, with the 9 samples before its confirming one;
    a jump back (a restarted logger) is counted and its rows dropped until the time passes
    the old line; a bogus first stamp (an hour early) is dropped alone, as a mid-file outlier
    (the rows after it, which confirm the real time line, are kept). Counted in the summary line
    and the bag's custom data; the bag holds exactly the rows kept, in order."""
    n = 4000

    def future(t):
        t[2000] += 1000.0

    def forward(t):
        t[2000:] += 100.0

    def back(t):
        t[3000:] -= 3.0

    def first_early(t):
        t[0] -= 3600.0

    cases = {  # edit: (dropped rows, duplicates, outliers, jump start, time jumps)
        'future': (future, [2000], 0, 1, 0, 0),
        'forward': (forward, [], 0, 0, 0, 1),
        'back': (back, list(range(3000, 3600)), 201, 399, 0, 1),  # 1 s behind: late
        'first_early': (first_early, [0], 0, 1, 0, 1),
    }
    for name, (edit, dropped, dup, outliers, start, jumps) in cases.items():
        src = tmp_path / f'{name}.csv'
        data = _shifted_log(src, n, edit)
        out = tmp_path / f'{name}_bag'
        line = _ok(_run(repo_root, src, '--out', out, *GENERIC, '--stamp-offset-s', '10'))
        assert (f'dropped {dup} duplicate/non-increasing stamps, {outliers} outlier stamps '
                f"(off the time line), {start} before a time jump's confirmation and 0 "
                f'non-finite rows; {jumps} time jump(s)') in line, (name, line)
        keep = np.setdiff1d(np.arange(n), np.array(dropped, dtype=int))
        assert f'{keep.size} samples' in line, (name, line)
        rec = read_imu_bag(out)
        np.testing.assert_allclose(rec.t_s, data[keep, 0] + 10.0, rtol=0, atol=1e-6)
        np.testing.assert_allclose(rec.gyro_rad_s, data[keep, 1:4], rtol=1e-8)
        with open(out / 'metadata.yaml') as fh:
            custom = yaml.safe_load(fh)['rosbag2_bagfile_information']['custom_data']
        assert custom['zupt_import.dropped_time_outliers'] == str(outliers)
        assert custom['zupt_import.time_jumps'] == str(jumps)
