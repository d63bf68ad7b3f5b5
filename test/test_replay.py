"""Specification of `zupt_ros.cli.replay`: a bag in, trajectory.csv + summary.json + an output
bag +
report.png out, with the numbers of `Navigator.run` on the same samples.

The main fixture replays the shipped sample bag (data/xio_short_walk/bag: the x-io short walk, a
closed loop of about 23 m) once. Reference values come from the navigator run directly on
`bagio.read_imu_bag` of the same bag, and the ENU conversions from `zupt_ros.ros.frames`.

Input: messages in recorded order, every one through the node's input gate (nothing dropped or
sorted before it): a restarted driver's stamps going back re-initialise the navigation and are
counted (``time_jumps``), a single future stamp is rejected alone; ``duration_s`` comes from
the accepted samples; a bag of one message, of zero stamps, wholly rejected or wholly at full
scale is refused with one line (`bagio.BagError`).
"""

import csv
import io
import json
import math
import os
import re
from types import SimpleNamespace

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from zupt_ros.cli import replay
from zupt_ros.core import kernel
from zupt_ros.core.input_gate import CLIP_KEYS, estimate_rate_hz
from zupt_ros.core.pipeline import Navigator
from zupt_ros.core.so3 import quaternion_to_dcm
from zupt_ros.io import bagio
from zupt_ros.ros import frames

SAMPLE_BAG = 'data/xio_short_walk/bag'


def nav_time_s(rec):
    """The navigator's time of a recording read from a bag: seconds since the first stamp,
    from the integer ns (the time base of the input gate, the node's and the replay's)."""
    stamps = rec.notes['stamp_ns']
    return (stamps - stamps[0]) / 1e9


def _chunked_run(rec, chunk):
    """`Navigator.run` over the recording in chunks, results joined (full covariance kept)."""
    nav = Navigator()
    parts = []
    t = nav_time_s(rec)
    for a in range(0, len(rec), chunk):
        parts.append(nav.run(t[a:a + chunk], rec.gyro_rad_s[a:a + chunk],
                             rec.accel_m_s2[a:a + chunk], keep_full_covariance=True))
    joined = {name: np.concatenate([getattr(p, name) for p in parts])
              for name in ('t_s', 'position', 'velocity', 'attitude', 'position_covariance',
                           'covariance', 'stance', 'aligned', 'sigma_par', 'sigma_perp',
                           'sigma_par_analytic', 'sigma_perp_analytic', 'gyro_bias')}
    joined['rejections'] = parts[-1].rejections
    joined['clipped'] = parts[-1].clipped
    return nav, SimpleNamespace(**joined)


@pytest.fixture(scope='module')
def sample(repo_root, tmp_path_factory):
    """The sample bag replayed with default settings (arrays kept); as references, the navigator
    on `read_imu_bag` of the same bag fed the same chunks (``ref``), and in one batch."""
    out = tmp_path_factory.mktemp('replay_sample')
    bag = repo_root / SAMPLE_BAG
    result = replay.replay_bag(bag, out, keep_arrays=True)
    rec = bagio.read_imu_bag(bag)
    nav, ref = _chunked_run(rec, replay.DEFAULT_CHUNK_SAMPLES)
    batch = Navigator().run(nav_time_s(rec), rec.gyro_rad_s, rec.accel_m_s2)
    return {'out': out, 'result': result, 'rec': rec, 'ref': ref, 'nav': nav, 'bag': bag,
            'batch': batch}


def _read_csv(path):
    with open(path, newline='') as fh:
        rows = list(csv.reader(fh))
    return rows[0], rows[1:]


def _messages(bag_dir):
    out = {}
    with AnyReader([bag_dir], default_typestore=bagio.ros2_typestore()) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        for conn, t_ns, raw in reader.messages():
            out.setdefault(conn.topic, []).append((t_ns, reader.deserialize(raw, conn.msgtype)))
    return types, out


# -- the sample walk --------------------------------------------------------------------------


def test_sample_walk_ends_inside_its_3_sigma_ellipse(sample):
    """Default config on the x-io short walk (a closed loop of about 23 m in 17 strides): the
    end's offset from the start lies inside the filter's final 3-sigma horizontal ellipse."""
    s = sample['result'].summary
    closure = s['loop_closure_m']
    assert closure['3d'] >= closure['horizontal']
    assert 15.0 < s['distance_m'] < 35.0 and s['strides'] >= 12
    assert closure['horizontal_percent_of_distance'] == pytest.approx(
        100 * closure['horizontal'] / s['distance_m'])
    a = sample['result'].arrays
    p = a['position'][a['aligned']]
    cov = a['position_covariance'][a['aligned']][-1][:2, :2]
    d = p[-1, :2] - p[0, :2]
    assert float(d @ np.linalg.solve(cov, d)) < 9.0


@pytest.mark.xfail(strict=True, reason="accuracy target not met by the default filter: the "
                   "invariant EKF with correlated ZUPTs and per-step heading noise closes this "
                   "loop to 0.073 m (README, accuracy section; issue 10)")
def test_sample_walk_closes_its_loop_to_the_accuracy_target(sample):
    """Target of the accuracy evaluation: the x-io short walk ends within 6 cm (horizontally)
    of where it started."""
    assert sample['result'].summary['loop_closure_m']['horizontal'] < 0.06


def test_trajectory_csv_layout(sample):
    """trajectory.csv: the exact header, one row per IMU message, t = the header stamp printed
    exactly from the integer nanoseconds, all fields numeric (nan before alignment)."""
    header, rows = _read_csv(sample['out'] / 'trajectory.csv')
    assert ','.join(header) == (
        't,x,y,z,qx,qy,qz,qw,vx,vy,vz,stance,sigma_par,sigma_perp,sigma_par_analytic,'
        'sigma_perp_analytic,cov_xx,cov_xy,cov_xz,cov_yy,cov_yz,cov_zz,ratio_par,ratio_perp,'
        'monitor_level')
    assert tuple(header) == replay.TRAJECTORY_COLUMNS
    rec = sample['rec']
    assert len(rows) == len(rec) == sample['result'].summary['samples']
    stamps = rec.notes['stamp_ns']
    for k in (0, 1, 777, len(rows) - 1):
        sec, frac = rows[k][0].split('.')
        assert int(sec) * 10**9 + int(frac) == stamps[k] and len(frac) == 9
    values = np.array(rows, dtype=float)
    assert set(np.unique(values[:, 11])) == {0.0, 1.0}
    assert np.isfinite(values[:, 1:12]).all()


def test_csv_is_the_navigator_in_enu(sample):
    """The CSV equals `Navigator.run` on the same samples converted to ENU, to the printed
    precision: x = east, y = north, z = up; quaternion of the
    sensor in ENU (frames.c_bn_to_enu_quaternion_xyzw); velocity; stance; all four sigmas; the
    position covariance R P R^T."""
    _, rows = _read_csv(sample['out'] / 'trajectory.csv')
    v = np.array(rows, dtype=float)
    ref = sample['ref']
    pos = ref.position
    np.testing.assert_allclose(v[:, 1:4], np.column_stack([pos[:, 1], pos[:, 0], -pos[:, 2]]),
                               atol=1e-6)
    vel = ref.velocity
    np.testing.assert_allclose(v[:, 8:11], np.column_stack([vel[:, 1], vel[:, 0], -vel[:, 2]]),
                               atol=1e-6)
    picks = np.linspace(0, len(ref.t_s) - 1, 60).astype(int)
    for k in picks:
        q = frames.c_bn_to_enu_quaternion_xyzw(quaternion_to_dcm(ref.attitude[k]))
        np.testing.assert_allclose(v[k, 4:8], q, atol=2e-9)
        cov = frames.ned_to_enu_covariance(ref.position_covariance[k])
        np.testing.assert_allclose(v[k, 16:22], cov[np.triu_indices(3)], atol=1e-11)
    np.testing.assert_array_equal(v[:, 11].astype(bool), ref.stance)
    for col, name in zip(range(12, 16), ('sigma_par', 'sigma_perp', 'sigma_par_analytic',
                                         'sigma_perp_analytic'), strict=True):
        expected = getattr(ref, name)
        np.testing.assert_array_equal(np.isnan(v[:, col]), np.isnan(expected))
        ok = ~np.isnan(expected)
        np.testing.assert_allclose(v[ok, col], expected[ok], atol=6e-10, rtol=0)


def test_csv_monitor_columns_are_the_monitor_over_the_sigmas(sample):
    """ratio_par / ratio_perp = filter sigma / bound (nan without a bound), monitor_level what
    `core.monitor.monitor_columns` (default thresholds) makes of the stamps and sigmas; the
    summary's "monitor" counts the levels."""
    from zupt_ros.core.monitor import monitor_columns

    _, rows = _read_csv(sample['out'] / 'trajectory.csv')
    v = np.array(rows, dtype=float)
    ref = sample['ref']
    rp, rq, level = monitor_columns(sample['rec'].notes['stamp_ns'], ref.sigma_par,
                                    ref.sigma_perp, ref.sigma_par_analytic,
                                    ref.sigma_perp_analytic)
    np.testing.assert_array_equal(np.isnan(v[:, 22]), np.isnan(rp))
    ok = np.isfinite(rp)
    assert ok.sum() > 100
    np.testing.assert_allclose(v[ok, 22], rp[ok], atol=1e-6, rtol=1e-6)
    np.testing.assert_allclose(v[ok, 23], rq[ok], atol=1e-6, rtol=1e-6)
    np.testing.assert_array_equal(v[:, 24], level)
    m = sample['result'].summary['monitor']
    assert m['samples_with_bound'] == ok.sum()
    assert m['fraction_ok'] == pytest.approx(np.mean(level[ok] == 0))


def test_chunked_replay_equals_batch_navigator(sample):
    """The replay feeds the navigator in chunks; its per-sample arrays equal one
    `Navigator.run` over all samples (positions to 1e-6 m, identical stance and alignment)."""
    arrays = sample['result'].arrays
    ref = sample['batch']
    np.testing.assert_array_equal(arrays['stamp_ns'], sample['rec'].notes['stamp_ns'])
    np.testing.assert_array_equal(arrays['stance'], ref.stance)
    np.testing.assert_array_equal(arrays['aligned'], ref.aligned)
    np.testing.assert_allclose(arrays['position'], ref.position, atol=1e-6, rtol=0)
    np.testing.assert_allclose(arrays['position_covariance'], ref.position_covariance,
                               atol=1e-10, rtol=1e-6)


def test_stamps_taken_on_delivery_in_packets_are_reported_and_cost_accuracy(sample, tmp_path):
    """The same samples stamped as a driver that reads its buffer every 10 ms (packets of 4
    at 400 Hz) and stamps each message on arrival: ``short_step_fraction`` (steps below half
    a period, `input_gate.short_step_fraction`) reads 3/4 against the sample bag's 0, and the
    loop closes several times worse (each step is integrated as stamped;
    bench/rate_robustness.py, variant burst)."""
    s = json.loads((sample['out'] / 'summary.json').read_text())
    assert s['short_step_fraction'] == 0.0
    rec = sample['rec']
    t = nav_time_s(rec) + 1.0
    last = np.minimum(np.arange(t.size) // 4 * 4 + 3, t.size - 1)
    stamps = t[last] + 1e-6 * (np.arange(t.size) % 4)
    bag = bagio.write_imu_bag(tmp_path / 'packets', stamps, rec.gyro_rad_s, rec.accel_m_s2)
    out = tmp_path / 'out'
    out.mkdir()
    packets = replay.replay_bag(bag, out, write_report=False).summary
    assert packets['short_step_fraction'] == pytest.approx(0.75, abs=1e-3)
    assert sum(packets['rejections'].values()) == 0 and packets['samples'] == s['samples']
    assert (packets['loop_closure_m']['horizontal']
            > 3.0 * s['loop_closure_m']['horizontal'])


def test_summary_json(sample):
    """summary.json is strict JSON (no NaN) holding every key of SUMMARY_KEYS, consistent with
    the navigator: samples, duration, rate, gait, strides, final position (ENU), final sigmas
    (filter, analytic, exact predictor), loop closure, throughput, rejections, per-axis clip
    counts."""
    text = (sample['out'] / 'summary.json').read_text()

    def no_constants(name):
        raise AssertionError(f'non-standard JSON constant {name}')

    s = json.loads(text, parse_constant=no_constants)
    assert set(replay.SUMMARY_KEYS) <= set(s)
    rec, nav = sample['rec'], sample['nav']
    assert s['kernel'] == kernel.BACKEND  # the filter loop used: c or python
    # (the shipped stamps are epoch seconds: float64 resolves them to ~2.4e-7 s)
    assert s['samples'] == 16334 and s['duration_s'] == pytest.approx(rec.duration_s, abs=1e-6)
    assert s['rate_hz'] == pytest.approx(nav.rate_hz, rel=1e-12)
    assert s['strides'] == nav.gait.strides
    assert s['distance_m'] == pytest.approx(nav.gait.distance_m)
    assert s['stance_fraction'] == pytest.approx(nav.gait.stance_fraction)
    for key in ('stride_period_s', 'stance_s', 'stride_length_m', 'mean_speed_mps'):
        assert s['gait'][key] == pytest.approx(getattr(nav.gait, key))
    end = sample['ref'].position[-1]
    np.testing.assert_allclose(s['final_position_m'], [end[1], end[0], -end[2]], atol=1e-6)
    assert s['loop_closure_m']['horizontal'] == pytest.approx(math.hypot(end[0], end[1]),
                                                              abs=1e-6)
    assert s['loop_closure_m']['3d'] == pytest.approx(float(np.linalg.norm(end)), abs=1e-6)
    sig = s['final_sigma_m']
    ref = sample['ref']
    assert sig['filter']['par'] == pytest.approx(ref.sigma_par[-1], rel=1e-6)
    assert sig['analytic']['perp'] == pytest.approx(ref.sigma_perp_analytic[-1], rel=1e-6)
    assert s['exact_predictor'] == 'ok'
    assert 0 < sig['exact_predictor']['par'] and 0 < sig['exact_predictor']['perp']
    assert s['final_sigma_ratio_filter_to_analytic']['par'] == pytest.approx(
        sig['filter']['par'] / sig['analytic']['par'])
    assert s['rejections'] == ref.rejections and s['samples_per_s'] > 0
    assert s['clipped'] == ref.clipped == dict.fromkeys(CLIP_KEYS, 0)
    assert s['frame_id'] == 'imu_link' and s['topic'] == '/imu/data_raw'
    assert s['config']['node.publish_rate_hz'] == 50.0


def test_report_png(sample):
    """report.png is written (a PNG image)."""
    data = (sample['out'] / 'report.png').read_bytes()
    assert data[:8] == b'\x89PNG\r\n\x1a\n' and len(data) > 20_000


# -- the output bag ---------------------------------------------------------------------------


def test_output_bag_topics_and_rates(sample):
    """output_bag/ is a ROS 2 mcap bag rosbags reads, with the node's five topics and types.
    Pose and odometry: once aligned, on the first sample of each 20 ms tick (50 Hz); analytic
    pose once the gait is known; stance at every tick and at every change of the flag."""
    bag_dir = sample['out'] / replay.OUTPUT_BAG_NAME
    assert (bag_dir / 'metadata.yaml').is_file() and list(bag_dir.glob('*.mcap'))
    types, msgs = _messages(bag_dir)
    assert types == replay.OUTPUT_TOPICS
    counts = sample['result'].summary['output_messages']
    assert {k: len(v) for k, v in msgs.items()} == counts
    ref = sample['ref']
    stamps = sample['rec'].notes['stamp_ns']
    aligned_s = (stamps[-1] - stamps[np.argmax(ref.aligned)]) / 1e9
    assert abs(counts['/zupt_node/pose'] - 50 * aligned_s) <= 2
    assert counts['/zupt_node/odom'] == counts['/zupt_node/pose']
    known_s = (stamps[-1] - stamps[np.argmax(np.isfinite(ref.sigma_par_analytic))]) / 1e9
    assert abs(counts['/zupt_node/analytic_pose'] - 50 * known_s) <= 2
    changes = int(np.count_nonzero(ref.stance[1:] != ref.stance[:-1])) + int(ref.stance[0])
    duration_s = (stamps[-1] - stamps[0]) / 1e9
    assert 50 * duration_s <= counts['/zupt_node/stance'] <= 50 * duration_s + changes + 1
    pose_t = np.array([t for t, _ in msgs['/zupt_node/pose']])
    longest_step_ns = np.diff(stamps).max()  # the x-io stamps have a few longer steps
    assert np.all(np.diff(pose_t) > 0) and np.diff(pose_t).max() <= 20e6 + longest_step_ns


def test_output_bag_messages_match_the_navigator(sample):
    """Every output message is stamped with the IMU sample that produced it and carries the
    navigator's state there in ENU: pose and its 6x6 covariance (frames.pose_covariance_enu of
    the full error-state covariance, cross terms included); odometry in 'odom' with the twist in
    the sensor frame 'imu_link' (frames.body_velocity, frames.twist_covariance_body; angular rate
    = gyro less the filter's bias estimate at that sample); the analytic
    pose's horizontal covariance has eigenvalues eq. (11)^2 and eq. (12)^2; stance equals the
    detector flag."""
    _, msgs = _messages(sample['out'] / replay.OUTPUT_BAG_NAME)
    ref = sample['ref']
    index = {int(s): k for k, s in enumerate(sample['rec'].notes['stamp_ns'])}
    poses = msgs['/zupt_node/pose']
    for t_ns, msg in poses[:: max(1, len(poses) // 40)]:
        k = index[t_ns]
        stamp = msg.header.stamp
        assert stamp.sec * 10**9 + stamp.nanosec == t_ns and msg.header.frame_id == 'odom'
        p = msg.pose.pose.position
        np.testing.assert_allclose([p.x, p.y, p.z], frames.ned_to_enu_vector(ref.position[k]),
                                   atol=1e-12)
        o = msg.pose.pose.orientation
        c_bn = quaternion_to_dcm(ref.attitude[k])
        np.testing.assert_allclose([o.x, o.y, o.z, o.w],
                                   frames.c_bn_to_enu_quaternion_xyzw(c_bn), atol=1e-12)
        np.testing.assert_allclose(msg.pose.covariance.reshape(6, 6),
                                   frames.pose_covariance_enu(ref.covariance[k]),
                                   rtol=1e-12, atol=1e-20)
    # the navigator's rate: the input gate's estimate_rate_hz of the first 20 stamps
    first = nav_time_s(sample['rec'])[:20]
    gyro_var = Navigator().cfg.imu.arw_rad_per_sqrt_s**2 * estimate_rate_hz(first)
    odoms = msgs['/zupt_node/odom']
    for t_ns, msg in odoms[:: max(1, len(odoms) // 40)]:
        k = index[t_ns]
        assert msg.child_frame_id == 'imu_link'
        c_bn = quaternion_to_dcm(ref.attitude[k])
        lin = msg.twist.twist.linear
        np.testing.assert_allclose([lin.x, lin.y, lin.z],
                                   frames.body_velocity(c_bn, ref.velocity[k]), atol=1e-12)
        ang = msg.twist.twist.angular
        np.testing.assert_allclose([ang.x, ang.y, ang.z], sample['rec'].gyro_rad_s[k]
                                   - ref.gyro_bias[k], atol=1e-15)
        np.testing.assert_allclose(
            msg.twist.covariance.reshape(6, 6),
            frames.twist_covariance_body(ref.covariance[k], c_bn, ref.velocity[k], gyro_var),
            rtol=1e-12, atol=1e-20)
    for t_ns, msg in msgs['/zupt_node/analytic_pose'][::25]:
        k = index[t_ns]
        eig = np.linalg.eigvalsh(msg.pose.covariance.reshape(6, 6)[:2, :2])
        expected = sorted([ref.sigma_par_analytic[k] ** 2, ref.sigma_perp_analytic[k] ** 2])
        np.testing.assert_allclose(eig, expected, rtol=1e-9)
    for t_ns, msg in msgs['/zupt_node/stance']:
        assert msg.data == bool(ref.stance[index[t_ns]])


def test_walking_direction_follows_the_navigator(sample, repo_root):
    """The analytic pose needs the walking direction per sample; the replay takes the
    navigator's (`NavResult.walking_direction_ne`, chunk by chunk) and it equals
    `NavState.walking_direction_ne` of a sample-by-sample (`push`) run."""
    rec = sample['rec']
    t = nav_time_s(rec)
    nav = Navigator(rate_hz=estimate_rate_hz(t[:20]))  # as `run` infers it
    got = sample['result'].arrays['direction_ne']
    picks = set(np.linspace(0, len(rec) - 1, 400).astype(int).tolist())
    for k in range(len(rec)):
        state = nav.push(t[k], rec.gyro_rad_s[k], rec.accel_m_s2[k])
        if k in picks:
            np.testing.assert_allclose(got[k], state.walking_direction_ne, atol=1e-6)
    assert nav.gait.strides == sample['nav'].gait.strides


def test_chunk_size_does_not_change_the_output(sample, tmp_path):
    """A small chunk size (many `Navigator.run` calls) gives the same rows to the printed
    precision and the same output messages at the same stamps."""
    out = tmp_path / 'small_chunks'
    out.mkdir()
    res = replay.replay_bag(sample['bag'], out, chunk_samples=1000, write_report=False,
                            exact_predictor=False)
    _, a = _read_csv(out / 'trajectory.csv')
    _, b = _read_csv(sample['out'] / 'trajectory.csv')
    np.testing.assert_allclose(np.array(a, float), np.array(b, float), atol=2e-6, rtol=0)
    assert res.summary['output_messages'] == sample['result'].summary['output_messages']
    _, msgs_a = _messages(out / replay.OUTPUT_BAG_NAME)
    _, msgs_b = _messages(sample['out'] / replay.OUTPUT_BAG_NAME)
    for topic in replay.OUTPUT_TOPICS:
        assert [t for t, _ in msgs_a[topic]] == [t for t, _ in msgs_b[topic]]
    assert res.summary['exact_predictor'] == 'disabled'
    assert not (out / 'report.png').exists()


def _imu_cdr(ts, stamp_ns, frame_id, gyro, accel):
    types = ts.types
    vec = types['geometry_msgs/msg/Vector3']
    msg = types['sensor_msgs/msg/Imu'](
        header=bagio._header(ts, stamp_ns, frame_id),
        orientation=types['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=np.zeros(9), angular_velocity=vec(*map(float, gyro)),
        angular_velocity_covariance=np.zeros(9), linear_acceleration=vec(*map(float, accel)),
        linear_acceleration_covariance=np.zeros(9))
    return bytes(ts.serialize_cdr(msg, 'sensor_msgs/msg/Imu'))


def test_the_input_gate_of_the_node_applies(tmp_path):
    """A bag with a zero stamp, a foreign frame_id, a value beyond the hard limit and a gyro
    axis at full scale: the first three are rejected and counted under their reasons (as the
    node does), the last is navigated and counted as clipped; the navigator's time starts at the
    first valid stamp."""
    from zupt_ros.core.sim import simulate_walk
    walk = simulate_walk(6.0, rate_hz=100.0, seed=2)
    ts = bagio.ros2_typestore()
    base = 1_700_000_000 * 10**9
    rows = [(base + int(round(t * 1e9)), 'imu_link', g, a)
            for t, g, a in zip(walk.t_s, walk.gyro_rad_s, walk.accel_m_s2, strict=True)]
    k = 300
    rows[k] = (rows[k][0], 'imu_link', [40.0, 0.0, 0.0], rows[k][3])  # at 2000 deg/s full scale
    rows.insert(200, (0, 'imu_link', rows[200][2], rows[200][3]))
    rows.insert(400, (rows[400][0] + 1000, 'other', rows[400][2], rows[400][3]))
    rows.insert(500, (rows[500][0] + 2000, 'imu_link', [0.0, 0.0, 100.0], rows[500][3]))
    bag = tmp_path / 'bag'
    with bagio.BagWriter(bag, storage='mcap') as w:
        w.add_topic('/imu', 'sensor_msgs/msg/Imu')
        for i, (stamp, frame, g, a) in enumerate(rows):
            w.write_serialized('/imu', 'sensor_msgs/msg/Imu', _imu_cdr(ts, stamp, frame, g, a),
                               base + i)
    out = tmp_path / 'out'
    out.mkdir()
    res = replay.replay_bag(bag, out, write_report=False, exact_predictor=False,
                            keep_arrays=True)
    s = res.summary
    assert s['rejections'] == {'invalid_stamp': 1, 'frame_id_changed': 1, 'non_finite': 0,
                               'time_not_increasing': 0, 'time_outlier': 0, 'time_jump_start': 0,
                               'beyond_hard_limit': 1, 'rate_unknown': 0}
    assert s['clipped']['clipped_gyro_x'] == 1 and sum(s['clipped'].values()) == 1
    assert s['samples'] == len(rows) and s['frame_id'] == 'imu_link'
    assert int(res.arrays['accepted'].sum()) == len(rows) - 3
    _, csv_rows = _read_csv(out / 'trajectory.csv')
    assert len(csv_rows) == len(rows)


def _walk_bag(tmp_path, name, stamps_ns, walk_gyro, walk_accel, **kw):
    bag = tmp_path / name
    bagio.write_imu_messages(bag, stamps_ns, walk_gyro, walk_accel, **kw)
    out = tmp_path / f'{name}_out'
    out.mkdir()
    return bag, out


def test_bags_are_read_in_recorded_order_through_the_gate(tmp_path):
    """A restarted driver (stamps start again while the recorder's times go on): the jump is
    confirmed, navigation restarts, counted, with no sample lost (the ones held until the
    confirmation start the new line); not sorted into one interleaved stream."""
    from zupt_ros.core.sim import simulate_walk
    walk = simulate_walk(8, rate_hz=100.0, seed=41)
    base = 1_700_000_000 * 10**9
    one = base + np.rint(walk.t_s * 1e9).astype(np.int64)
    stamps = np.concatenate([one, one])  # the second run's stamps restart at base
    g = np.concatenate([walk.gyro_rad_s] * 2)
    a = np.concatenate([walk.accel_m_s2] * 2)
    log = base + np.arange(stamps.size, dtype=np.int64) * 10_000_000
    bag, out = _walk_bag(tmp_path, 'restart', stamps, g, a, log_times_ns=log)
    s = replay.replay_bag(bag, out, write_report=False, exact_predictor=False).summary
    assert s['time_jumps'] == 1 and s['time_jump_resets'] == 1
    assert sum(s['rejections'].values()) == 0 and s['samples'] == stamps.size
    span = (one[-1] - one[0]) / 1e9
    assert s['duration_s'] == pytest.approx(span + span)
    # The same walk twice from the origin: it ends where it ended the first time.
    single_bag, single_out = _walk_bag(tmp_path, 'single', one, walk.gyro_rad_s,
                                       walk.accel_m_s2)
    single = replay.replay_bag(single_bag, single_out, write_report=False,
                               exact_predictor=False).summary
    np.testing.assert_allclose(s['final_position_m'], single['final_position_m'], atol=1e-9)


def test_a_single_future_stamp_is_rejected_alone_and_duration_is_from_accepted_samples(
        tmp_path):
    from zupt_ros.core.sim import simulate_walk
    walk = simulate_walk(8, rate_hz=100.0, seed=42)
    base = 1_700_000_000 * 10**9
    stamps = base + np.rint(walk.t_s * 1e9).astype(np.int64)
    stamps[500] += 1000 * 10**9
    stamps[-1] += 1000 * 10**9  # the last one too: it must not set the duration
    bag, out = _walk_bag(tmp_path, 'future', stamps, walk.gyro_rad_s, walk.accel_m_s2)
    s = replay.replay_bag(bag, out, write_report=False, exact_predictor=False).summary
    assert s['rejections']['time_outlier'] == 2 and s['time_jumps'] == 0
    assert s['duration_s'] == pytest.approx(walk.t_s[-2] - walk.t_s[0])
    assert s['samples'] == walk.t_s.size


def test_a_bogus_first_stamp_leaves_times_and_summary_on_the_real_time_line(tmp_path):
    """The first message stamped 1 ns, then an 8 s walk: duration_s, aligned_at_s and
    walk_start_s come from the real time line (the navigation restarts at its first sample
    once it is confirmed), as for the same bag without the bogus message."""
    from zupt_ros.core.sim import simulate_walk
    walk = simulate_walk(8, rate_hz=100.0, seed=44)
    base = 1_700_000_000 * 10**9
    stamps = base + np.rint(walk.t_s * 1e9).astype(np.int64)
    bogus = np.concatenate([[1], stamps])
    g = np.concatenate([walk.gyro_rad_s[:1], walk.gyro_rad_s])
    a = np.concatenate([walk.accel_m_s2[:1], walk.accel_m_s2])
    bag, out = _walk_bag(tmp_path, 'first_1ns', bogus, g, a)
    s = replay.replay_bag(bag, out, write_report=False, exact_predictor=False).summary
    clean_bag, clean_out = _walk_bag(tmp_path, 'clean', stamps, walk.gyro_rad_s,
                                     walk.accel_m_s2)
    ref = replay.replay_bag(clean_bag, clean_out, write_report=False,
                            exact_predictor=False).summary
    assert s['time_jumps'] == 1 and s['time_jump_resets'] == 0
    assert sum(s['rejections'].values()) == 0
    for key in ('duration_s', 'aligned_at_s', 'walk_start_s'):
        assert s[key] == pytest.approx(ref[key], abs=1e-9), key
    np.testing.assert_allclose(s['final_position_m'], ref['final_position_m'], atol=1e-9)


def test_a_csv_write_failure_mid_replay_is_raised_and_nothing_left_running(sample, tmp_path):
    """trajectory.csv is written in a thread (`_CsvRows`), the bag decoded in another
    (`_Prefetched`): a full disk (the file a link to /dev/full) is raised by `replay_bag` as the
    OSError it is, whichever chunk hits it, and neither thread outlives the call."""
    import errno
    import threading

    if not os.path.exists('/dev/full'):
        pytest.skip('no /dev/full')
    out = tmp_path / 'full_disk'
    out.mkdir()
    (out / 'trajectory.csv').symlink_to('/dev/full')
    with pytest.raises(OSError) as err:
        replay.replay_bag(sample['bag'], out, chunk_samples=500, write_report=False,
                          exact_predictor=False)
    assert err.value.errno == errno.ENOSPC
    assert not [t for t in threading.enumerate()
                if t.name in ('zupt_replay_csv', 'zupt_replay_decode')]


def test_prefetched_chunks_keep_order_errors_and_stop_when_abandoned():
    """`_Prefetched` (the bag decoded in a thread): the items in order, the producer's error
    raised after the items before it, and an abandoned iteration stops the producer, which
    closes its source."""
    import threading

    closed = []

    def source(n, fail):
        try:
            yield from range(n)
            if fail:
                raise bagio.BagError('bad chunk')
        finally:
            closed.append(n)

    got = []
    with pytest.raises(bagio.BagError, match='bad chunk'):
        for item in replay._Prefetched(source(5, True)):
            got.append(item)
    assert got == [0, 1, 2, 3, 4] and closed == [5]
    endless = replay._Prefetched(source(10**9, False))
    for item in endless:
        if item == 3:
            break
    endless.close()
    assert closed == [5, 10**9]
    assert not [t for t in threading.enumerate() if t.name == 'zupt_replay_decode']


def test_bags_nothing_can_be_navigated_from_are_refused_with_one_line(tmp_path):
    from zupt_ros.core.sim import simulate_walk
    walk = simulate_walk(4, rate_hz=100.0, seed=43)
    base = 1_700_000_000 * 10**9
    stamps = base + np.rint(walk.t_s * 1e9).astype(np.int64)
    n = stamps.size
    cases = {
        'one': (stamps[:1], walk.gyro_rad_s[:1], walk.accel_m_s2[:1], 'cannot infer'),
        'zeros': (np.zeros(n, np.int64), walk.gyro_rad_s, walk.accel_m_s2,
                  f'all {n} rejected by the input rules (invalid_stamp {n})'),
        'nan': (stamps, np.full((n, 3), np.nan), walk.accel_m_s2, 'non_finite'),
        'saturated': (stamps, np.full((n, 3), 40.0), walk.accel_m_s2, 'full scale'),
    }
    for name, (st_, g, a, message) in cases.items():
        bag, out = _walk_bag(tmp_path, name, st_, g, a)
        with pytest.raises(bagio.BagError, match=re.escape(message)) as err:
            replay.replay_bag(bag, out, write_report=False, exact_predictor=False)
        assert '\n' not in str(err.value)


# -- building blocks --------------------------------------------------------------------------


def _csv_text(fields):
    return replay.format_csv_rows(fields).decode()


def test_fixed_point_formatter_equals_python_formatting():
    """The vectorised CSV formatter prints what Python's '%.{d}f' prints, for random values of
    every magnitude and sign, zero, values that round up to the next power of ten, huge values
    (slow path), nan and +-inf."""
    rng = np.random.default_rng(3)
    values = np.concatenate([
        rng.normal(size=2000) * 10.0 ** rng.integers(-12, 9, size=2000),
        [0.0, -0.0, 1.0, -1.0, 9.9999999996, -9.9999995, 0.5e-6, 123456789.25, 1e13, -3e15],
        [np.nan, np.inf, -np.inf],
    ])
    for decimals in (0, 6, 9, 12):
        text = _csv_text([replay._fixed_field(values, decimals)]).splitlines()
        expected = [f'{v:.{decimals}f}' for v in values.tolist()]
        expected = [e[1:] if e.startswith('-') and float(e) == 0 else e for e in expected]
        assert text == expected


def test_stamp_and_row_assembly():
    """Stamps print exactly from integer ns (epoch-sized too); fields join with commas, one
    newline per row."""
    stamps = np.array([0, 5, 1_700_000_000_123_456_789, 41_618_029_590])
    text = _csv_text([replay._stamp_field(stamps), replay._fixed_field(np.arange(4.0), 1)])
    assert text == ('0.000000000,0.0\n0.000000005,1.0\n1700000000.123456789,2.0\n'
                    '41.618029590,3.0\n')


def test_exact_predictor_curve_reports_why_not():
    """Without a gait estimate the exact predictor curve is skipped with a reason."""
    from zupt_ros.core.config import NavConfig

    curve, status = replay.exact_predictor_curve(
        NavConfig(), {'stride_period_s': math.nan, 'stance_s': 0.5, 'stride_length_m': 1.4},
        100.0, 30.0)
    assert curve is None and 'gait' in status
    curve, status = replay.exact_predictor_curve(
        NavConfig(), {'stride_period_s': 1.1, 'stance_s': 0.5, 'stride_length_m': 1.4},
        100.0, 30.0, lead_in_rest_s=2.0)
    assert status == 'ok' and curve[0][-1] == pytest.approx(30.0, abs=0.011)
    assert np.all(np.diff(curve[2]) >= 0) and curve[2][-1] > curve[1][-1] * 0.5


def test_progressless_stream_reads_a_ros1_bag_the_same(sample, tmp_path):
    """A ROS 1 copy of the first 4000 samples replays to the same trajectory rows as the ROS 2
    mcap copy (the replay reads all bag kinds through bagio)."""
    rec = sample['rec']
    sl = slice(0, 4000)
    outs = []
    for name in ('walk.bag', 'walk_mcap'):
        bag = tmp_path / name
        bagio.write_imu_bag(bag, rec.t_s[sl], rec.gyro_rad_s[sl], rec.accel_m_s2[sl])
        out = tmp_path / f'out_{name}'
        out.mkdir()
        replay.replay_bag(bag, out, write_report=False, exact_predictor=False)
        outs.append((out / 'trajectory.csv').read_bytes())
    assert outs[0] == outs[1]
    assert len(io.BytesIO(outs[0]).readlines()) == 4001
