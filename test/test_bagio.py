"""Specification of zupt_ros.io.bagio: Imu bags in and out, and a small generic bag writer.

All bags are real files written with rosbags into tmp_path and read back with rosbags'
AnyReader (mcap, sqlite3, zstd-compressed, ROS 1 .bag). Round trips are exact: header stamps
to the nanosecond, values to the last float64 bit. Damaged or unsuitable bags raise BagError
(a ValueError) with a message saying what is wrong. Indexed mcap bags are read straight
from their chunks (vectorised): exactly what rosbags' reader yields, in its order.
"""

import shutil

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from zupt_ros.core.sim import simulate_walk
from zupt_ros.io import bagio
from zupt_ros.io.bagio import (
    IMU_MSGTYPE,
    BagError,
    BagWriter,
    iter_imu_messages,
    list_imu_topics,
    list_topics,
    make_bool,
    make_odometry,
    make_pose_with_covariance_stamped,
    read_imu_bag,
    ros1_typestore,
    ros2_typestore,
    write_imu_bag,
    write_recording_bag,
    write_ros1_imu_bag,
)
from zupt_ros.io.datasets import load_preset

NS = 1_000_000_000


@pytest.fixture(scope='module')
def walk(data_dir):
    """The first 18 s of the real x-io short walk (7056 samples, device stamps from 0 s)."""
    return load_preset('xio', data_dir / 'xio-gait-tracking' / 'short_walk.csv')


def _random_imu(n=500, seed=7):
    """Stamps that are whole ns (so t_s -> ns is exact) plus random float64 values."""
    rng = np.random.default_rng(seed)
    stamps_ns = np.cumsum(rng.integers(1_000_000, 4_000_000, n)).astype(np.int64)
    return stamps_ns, stamps_ns / 1e9, rng.normal(0, 2, (n, 3)), rng.normal(0, 9, (n, 3))


def _imu_msg(stamp_ns, gyro, accel, frame_id='imu_link'):
    """A sensor_msgs/msg/Imu object built directly from the rosbags typestore classes."""
    types = ros2_typestore().types
    vec = types['geometry_msgs/msg/Vector3']
    return types[IMU_MSGTYPE](
        header=types['std_msgs/msg/Header'](
            stamp=types['builtin_interfaces/msg/Time'](sec=int(stamp_ns) // NS,
                                                       nanosec=int(stamp_ns) % NS),
            frame_id=frame_id),
        orientation=types['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=np.zeros(9),
        angular_velocity=vec(x=float(gyro[0]), y=float(gyro[1]), z=float(gyro[2])),
        angular_velocity_covariance=np.zeros(9),
        linear_acceleration=vec(x=float(accel[0]), y=float(accel[1]), z=float(accel[2])),
        linear_acceleration_covariance=np.zeros(9),
    )


def _stamp_ns(msg):
    return msg.header.stamp.sec * NS + msg.header.stamp.nanosec


def _bag_bytes(path):
    files = [path] if path.is_file() else [p for p in path.iterdir() if p.name != 'metadata.yaml']
    return sum(p.stat().st_size for p in files)


STORAGE_CASES = {
    'mcap': ('bag', dict(storage='mcap')),
    'sqlite3': ('bag', dict(storage='sqlite3')),
    'mcap_zstd': ('bag', dict(storage='mcap', compress=True)),
    'sqlite3_zstd': ('bag', dict(storage='sqlite3', compress=True)),
    'ros1': ('walk.bag', {}),
    'ros1_lz4': ('walk.bag', dict(compress=True)),
}


@pytest.mark.parametrize('case', list(STORAGE_CASES))
def test_round_trip_is_exact_in_every_storage(tmp_path, walk, case):
    """A real walk written as Imu messages reads back with identical t_s (header stamps, exact
    ns), gyro and accel float64 values, frame id, topic and covariances."""
    name, kw = STORAGE_CASES[case]
    path = tmp_path / name
    cov = np.diag([1e-4, 2e-4, 3e-4])
    write_recording_bag(path, walk, frame_id='left_foot_imu', angular_velocity_covariance=cov,
                        linear_acceleration_covariance=[0.01, 0.02, 0.03], **kw)
    rec = read_imu_bag(path)
    np.testing.assert_array_equal(rec.notes['stamp_ns'], np.rint(walk.t_s * 1e9).astype(np.int64))
    np.testing.assert_array_equal(rec.t_s, walk.t_s)
    np.testing.assert_array_equal(rec.gyro_rad_s, walk.gyro_rad_s)
    np.testing.assert_array_equal(rec.accel_m_s2, walk.accel_m_s2)
    assert rec.notes['frame_id'] == 'left_foot_imu' and rec.notes['topic'] == '/imu/data_raw'
    assert rec.notes['storage'] == ('ros1' if name.endswith('.bag') else kw['storage'])
    np.testing.assert_array_equal(rec.notes['angular_velocity_covariance'], cov)
    np.testing.assert_array_equal(rec.notes['linear_acceleration_covariance'],
                                  np.diag([0.01, 0.02, 0.03]))
    assert rec.notes['orientation_provided'] is False
    assert rec.dropped_duplicates == 0 and rec.rate_hz == pytest.approx(walk.rate_hz)


def test_compression_really_compresses(tmp_path, walk):
    """compress=True makes each storage less than half as large on the real walk."""
    for name, kw in (('bag', {}), ('bag', {'storage': 'sqlite3'}), ('walk.bag', {})):
        plain, packed = tmp_path / 'plain' / name, tmp_path / 'packed' / name
        plain.parent.mkdir(exist_ok=True)
        packed.parent.mkdir(exist_ok=True)
        write_recording_bag(plain, walk, **kw)
        write_recording_bag(packed, walk, compress=True, **kw)
        assert _bag_bytes(packed) < 0.5 * _bag_bytes(plain)
        shutil.rmtree(plain.parent)
        shutil.rmtree(packed.parent)


def test_epoch_stamps_keep_every_nanosecond(tmp_path):
    """With stamp_offset_s = 1.7e9 s the header stamps are offset + round(t * 1e9) ns exactly,
    although float64 seconds near 1.7e9 resolve only ~0.24 us."""
    stamps_ns, t_s, gyro, accel = _random_imu()
    path = tmp_path / 'bag'
    write_imu_bag(path, t_s, gyro, accel, stamp_offset_s=1_700_000_000.0)
    rec = read_imu_bag(path)
    np.testing.assert_array_equal(rec.notes['stamp_ns'], stamps_ns + 1_700_000_000 * NS)
    np.testing.assert_allclose(rec.t_s, t_s + 1.7e9, rtol=0, atol=1e-6)
    stream = list(iter_imu_messages(path, with_stamp_ns=True))
    assert [s[4] for s in stream] == (stamps_ns + 1_700_000_000 * NS).tolist()


def test_messages_match_the_rosbags_serializer_byte_for_byte(tmp_path):
    """The numpy encoders give the bytes rosbags' own serializer produces for the same
    message, in CDR (ROS 2) and ROS 1 format; orientation is flagged unknown (REP-145)."""
    _, t_s, gyro, accel = _random_imu(50)
    for path, store, ser in ((tmp_path / 'b2', ros2_typestore(), 'serialize_cdr'),
                             (tmp_path / 'b1.bag', ros1_typestore(), 'serialize_ros1')):
        write_imu_bag(path, t_s, gyro, accel, frame_id='imu')
        with AnyReader([path], default_typestore=ros2_typestore()) as reader:
            for count, (conn, bag_t_ns, raw) in enumerate(reader.messages()):
                msg = reader.deserialize(raw, conn.msgtype)
                assert bytes(getattr(store, ser)(msg, IMU_MSGTYPE)) == bytes(raw)
                assert msg.orientation_covariance[0] == -1.0 and msg.orientation.w == 1.0
                assert msg.angular_velocity.y == gyro[count, 1]
                assert bag_t_ns == _stamp_ns(msg)
        assert count == 49


def test_unusual_encodings_are_decoded_by_the_generic_path(tmp_path):
    """Big-endian CDR and per-message frame ids of different lengths (written with rosbags'
    serializer) read back exactly; the distinct frame ids are reported."""
    _, t_s, gyro, accel = _random_imu(40)
    store = ros2_typestore()
    path = tmp_path / 'mixed'
    with BagWriter(path) as bag:
        for i in range(40):
            stamp_ns = round(t_s[i] * 1e9)
            msg = _imu_msg(stamp_ns, gyro[i], accel[i], 'imu' if i % 3 else 'imu_link_long_name')
            data = store.serialize_cdr(msg, IMU_MSGTYPE, little_endian=bool(i % 2))
            bag.write_serialized('/imu', IMU_MSGTYPE, data, stamp_ns)
    rec = read_imu_bag(path)
    np.testing.assert_array_equal(rec.gyro_rad_s, gyro)
    np.testing.assert_array_equal(rec.accel_m_s2, accel)
    assert rec.notes['frame_ids'] == ['imu', 'imu_link_long_name']


def _write_messy_bag(path):
    """Receive (bag) time increasing, header stamps locally shuffled (displacements < 20
    messages), 3 repeated stamps, 2 NaN messages: 3003 messages, 2998 good unique stamps."""
    stamps_ns, _, gyro, accel = _random_imu(3000, seed=3)
    rng = np.random.default_rng(4)
    order = np.argsort(np.arange(3000) + rng.uniform(0, 20, 3000))
    order = np.concatenate([order, order[[100, 2000, 2999]]])  # repeat 3 messages
    gyro_w = gyro[order].copy()
    gyro_w[[500, 1500]] = np.nan
    receive_ns = np.concatenate([stamps_ns, stamps_ns[-1] + np.arange(1, 4) * 1000]) + 50_000
    with BagWriter(path) as bag:
        for k, i in enumerate(order):
            msg = _imu_msg(stamps_ns[i], gyro_w[k], accel[i])
            bag.write('/imu/data_raw', IMU_MSGTYPE, msg, int(receive_ns[k]))
    return stamps_ns, order, path

def test_stamps_are_sorted_duplicates_and_nonfinite_dropped_and_counted(tmp_path):
    """read_imu_bag orders by header stamp, keeps the first of equal stamps and drops NaN
    messages; the streaming reader yields the very same samples in the same order."""
    stamps_ns, order, path = _write_messy_bag(tmp_path / 'bag')
    with AnyReader([path]) as reader:
        bag_order_ns = [_stamp_ns(reader.deserialize(raw, c.msgtype))
                        for c, _, raw in reader.messages()]
    assert not np.all(np.diff(bag_order_ns) > 0)  # the bag really is out of stamp order
    rec = read_imu_bag(path)
    assert rec.notes['messages_read'] == 3003
    assert rec.notes['dropped_nonfinite'] == 2 and rec.dropped_duplicates == 3
    nan_stamps = stamps_ns[order[[500, 1500]]]
    np.testing.assert_array_equal(rec.notes['stamp_ns'], np.setdiff1d(stamps_ns, nan_stamps))
    stream = iter_imu_messages(path)
    items = list(stream)
    assert stream.dropped_duplicates == 3 and stream.dropped_nonfinite == 2
    assert [s.t_s for s in items] == rec.t_s.tolist()
    np.testing.assert_array_equal(np.array([s.gyro_rad_s for s in items]), rec.gyro_rad_s)
    np.testing.assert_array_equal(np.array([s.accel_m_s2 for s in items]), rec.accel_m_s2)
    assert {s.frame_id for s in items} == {'imu_link'}


def test_recorded_order_yields_every_message_as_recorded(tmp_path):
    """write_imu_messages writes stamps, values and frame ids exactly as given (zero, negative,
    repeated, backwards stamps; NaN; two frame ids) at the given bag times; the stream with
    ``recorded_order=True`` yields every message in bag-time order, nothing dropped."""
    stamps = np.array([5 * 10**9, 0, -3 * 10**9, 5 * 10**9, 4 * 10**9, 7 * 10**9], np.int64)
    gyro = np.arange(18, dtype=float).reshape(6, 3)
    gyro[3, 1] = np.nan
    accel = -gyro
    frames = ['imu_link', 'imu_link', 'other', 'imu_link', 'imu_link', 'other']
    log = np.array([10, 20, 30, 50, 40, 60], np.int64) * 10**6  # rows 3 and 4 received swapped
    path = bagio.write_imu_messages(tmp_path / 'raw', stamps, gyro, accel, frame_ids=frames,
                                    log_times_ns=log)
    order = np.argsort(log)
    blocks = list(iter_imu_messages(path, recorded_order=True).iter_blocks())
    got_stamps = np.concatenate([b[0] for b in blocks])
    np.testing.assert_array_equal(got_stamps, stamps[order])
    np.testing.assert_array_equal(np.concatenate([b[2] for b in blocks]), gyro[order])
    np.testing.assert_array_equal(np.concatenate([b[3] for b in blocks]), accel[order])
    assert list(np.concatenate([b[4] for b in blocks])) == [frames[k] for k in order]
    stream = iter_imu_messages(path)  # the stamp-order reader drops and sorts
    assert len(list(stream)) < len(stamps)


def test_a_message_later_than_the_reorder_window_is_dropped_not_yielded_backwards(tmp_path):
    """A message received ~6400 messages after its stamp is beyond the stream's reorder window:
    the stream skips and counts it (never yielding time backwards) while read_imu_bag, which
    sorts the whole topic, keeps it."""
    n = 10_000
    stamps_ns = (np.arange(n, dtype=np.int64) + 1) * 2_500_000
    order = np.delete(np.arange(n), 100)
    order = np.insert(order, 6500, 100)
    path = tmp_path / 'late'
    with BagWriter(path) as bag:
        for k, i in enumerate(order):
            msg = _imu_msg(stamps_ns[i], (0.0, 0.0, 0.1), (0.0, 0.0, 9.8))
            bag.write('/imu/data_raw', IMU_MSGTYPE, msg, int(stamps_ns[k]) + 1000)
    stream = iter_imu_messages(path)
    t = np.array([s.t_s for s in stream])
    assert np.all(np.diff(t) > 0)
    assert stream.dropped_duplicates == 1 and len(t) == n - 1
    assert stamps_ns[100] / 1e9 not in set(t.tolist())
    full = read_imu_bag(path)
    assert len(full) == n and full.dropped_duplicates == 0

def test_topic_is_auto_detected_only_when_unambiguous(tmp_path, walk):
    """One Imu topic is found by itself (other types ignored); two need an explicit choice and
    the error lists both."""
    path = tmp_path / 'two'
    n = 200
    with BagWriter(path) as bag:
        bag.write('/zupt/flag', 'std_msgs/msg/Bool', make_bool(True), 1)
    single = tmp_path / 'one'
    write_recording_bag(single, walk, topic='/left/imu')
    assert list_imu_topics(single) == ['/left/imu']
    assert read_imu_bag(single).notes['topic'] == '/left/imu'
    stamps_ns, t_s, gyro, accel = _random_imu(n)
    shutil.rmtree(path)
    store = ros2_typestore()
    with BagWriter(path) as bag:
        for topic in ('/left/imu', '/right/imu'):
            sub = tmp_path / topic.strip('/').replace('/', '_')
            write_imu_bag(sub, t_s, gyro, accel)
            with AnyReader([sub], default_typestore=store) as reader:
                for _conn, t_ns, raw in reader.messages():
                    bag.write_serialized(topic, IMU_MSGTYPE, raw, t_ns)
        bag.write('/zupt/flag', 'std_msgs/msg/Bool', make_bool(False), 5)
    assert list_imu_topics(path) == ['/left/imu', '/right/imu']
    assert list_topics(path)['/zupt/flag'] == 'std_msgs/msg/Bool'
    with pytest.raises(BagError, match='2 sensor_msgs/msg/Imu topics, choose one: /left/imu, '
                                       '/right/imu'):
        read_imu_bag(path)
    with pytest.raises(BagError, match='choose one'):
        iter_imu_messages(path)
    right = read_imu_bag(path, '/right/imu')
    assert len(right) == n and right.notes['topic'] == '/right/imu'


# --------------------------------------------------------------------------- bad bags


def _cut(path, keep_fraction):
    data_file = next(p for p in path.iterdir() if p.name != 'metadata.yaml')
    data = data_file.read_bytes()
    data_file.write_bytes(data[: int(len(data) * keep_fraction)])


def test_missing_path_and_non_bags_are_named(tmp_path):
    """A missing path, a plain directory, a stray file and a fake .bag each get their own
    message."""
    with pytest.raises(BagError, match='bag not found'):
        read_imu_bag(tmp_path / 'nothing')
    (tmp_path / 'dir').mkdir()
    with pytest.raises(BagError, match='has no metadata.yaml'):
        read_imu_bag(tmp_path / 'dir')
    (tmp_path / 'notes.txt').write_text('hello')
    with pytest.raises(BagError, match='not a bag'):
        list_imu_topics(tmp_path / 'notes.txt')
    (tmp_path / 'fake.bag').write_bytes(b'not a rosbag at all')
    with pytest.raises(BagError, match='not a ROS 1 bag'):
        read_imu_bag(tmp_path / 'fake.bag')
    (tmp_path / 'ros2.bag').mkdir()
    with pytest.raises(BagError, match='directory ending in .bag'):
        read_imu_bag(tmp_path / 'ros2.bag')
    assert issubclass(BagError, ValueError)


@pytest.mark.parametrize(('storage', 'compress', 'keep'), [
    ('mcap', False, 0.5), ('mcap', True, 0.5), ('mcap', False, 0.999), ('sqlite3', False, 0.5),
])
def test_truncated_bags_are_reported_as_corrupt_or_truncated(tmp_path, walk, storage, compress,
                                                             keep):
    """A real bag cut short (half, or only its last bytes) is refused, by the reader and the
    stream alike, and never read as fewer samples."""
    path = tmp_path / 'bag'
    write_recording_bag(path, walk, storage=storage, compress=compress)
    _cut(path, keep)
    with pytest.raises(BagError, match='corrupt or truncated'):
        read_imu_bag(path)
    with pytest.raises(BagError, match='corrupt or truncated'):
        iter_imu_messages(path)


def test_truncated_ros1_bag_is_reported(tmp_path, walk):
    """Half a ROS 1 bag is refused too."""
    path = tmp_path / 'walk.bag'
    write_recording_bag(path, walk)
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(BagError, match='corrupt or truncated'):
        read_imu_bag(path)


def test_corrupted_compressed_chunk_fails_while_reading(tmp_path, walk):
    """Bytes overwritten inside a zstd chunk (index intact) fail during decoding with a
    BagError, including for the streaming reader."""
    path = tmp_path / 'bag'
    write_recording_bag(path, walk, compress=True)
    data_file = path / 'bag.mcap'
    data = bytearray(data_file.read_bytes())
    middle = len(data) // 2
    data[middle : middle + 64] = b'\xff' * 64
    data_file.write_bytes(bytes(data))
    with pytest.raises(BagError, match='corrupt'):
        read_imu_bag(path)
    with pytest.raises(BagError, match='corrupt'):
        list(iter_imu_messages(path))


@pytest.mark.parametrize('seed', range(4))
def test_bytes_overwritten_in_an_uncompressed_bag_never_read_as_fewer_samples(tmp_path, seed):
    """4000 random bytes in the middle of an uncompressed mcap: the storage reader may skip the
    damaged records without a word (it does for seed 0: 1222 of 2336 messages); the reader and
    the stream check the count against the bag's index and refuse the bag as corrupt."""
    path = tmp_path / 'bag'
    write_recording_bag(path, simulate_walk(20.0, rate_hz=100.0, seed=1))
    data_file = path / 'bag.mcap'
    data = bytearray(data_file.read_bytes())
    middle = len(data) // 2
    data[middle : middle + 4000] = np.random.default_rng(seed).bytes(4000)
    data_file.write_bytes(bytes(data))
    with pytest.raises(BagError, match='corrupt'):
        read_imu_bag(path)
    with pytest.raises(BagError, match='corrupt'):
        list(iter_imu_messages(path))


def test_empty_bag_wrong_type_missing_topic_and_silent_topic(tmp_path, walk):
    """No Imu topic at all, an Imu topic without messages, a topic of another type and a topic
    that is not there each give a specific BagError."""
    empty = tmp_path / 'empty'
    with BagWriter(empty):
        pass
    with pytest.raises(BagError, match='no sensor_msgs/msg/Imu topic .*topics: none'):
        read_imu_bag(empty)
    flags = tmp_path / 'flags'
    with BagWriter(flags) as bag:
        bag.write('/zupt/flag', 'std_msgs/msg/Bool', make_bool(True), 10)
        bag.add_topic('/imu/silent', IMU_MSGTYPE)
    with pytest.raises(BagError, match="'/imu/silent' in bag .* has no messages"):
        read_imu_bag(flags)
    with pytest.raises(BagError, match="'/zupt/flag' has type std_msgs/msg/Bool, not sensor_msgs"):
        read_imu_bag(flags, '/zupt/flag')
    good = tmp_path / 'good'
    write_recording_bag(good, walk)
    with pytest.raises(BagError, match="'/imu/typo' not in bag .*Imu topics: /imu/data_raw"):
        read_imu_bag(good, '/imu/typo')


# --------------------------------------------------------------------------- writing


def test_write_imu_bag_refuses_bad_arrays_and_existing_paths(tmp_path):
    """NaN values, mismatched shapes, negative stamps and an existing output are errors; a
    ROS 1 writer needs a .bag name."""
    _, t_s, gyro, accel = _random_imu(20)
    bad = gyro.copy()
    bad[3, 0] = np.inf
    with pytest.raises(ValueError, match='gyro_rad_s holds non-finite'):
        write_imu_bag(tmp_path / 'a', t_s, bad, accel)
    with pytest.raises(ValueError, match=r'accel_m_s2 must have shape \(N, 3\)'):
        write_imu_bag(tmp_path / 'b', t_s, gyro, accel[:5])
    with pytest.raises(ValueError, match='stamp_offset_s'):
        write_imu_bag(tmp_path / 'c', t_s - 10.0, gyro, accel)
    with pytest.raises(ValueError, match='9 values, a 3x3 matrix or 3 variances'):
        write_imu_bag(tmp_path / 'd', t_s, gyro, accel, angular_velocity_covariance=[1, 2])
    write_imu_bag(tmp_path / 'e', t_s, gyro, accel)
    with pytest.raises(BagError, match='already exists'):
        write_imu_bag(tmp_path / 'e', t_s, gyro, accel)
    with pytest.raises(ValueError, match='must end in .bag'):
        write_ros1_imu_bag(tmp_path / 'f', t_s, gyro, accel)


def test_bag_writer_writes_pose_odometry_and_bool_messages(tmp_path):
    """The builders make typestore messages that survive a bag round trip field by field;
    a topic keeps one type."""
    cov = np.arange(36, dtype=float)
    path = tmp_path / 'out'
    with BagWriter(path, compress=True) as bag:
        bag.write('/zupt/pose', 'geometry_msgs/msg/PoseWithCovarianceStamped',
                  make_pose_with_covariance_stamped(5 * NS + 7, 'odom', (1.0, 2.0, 3.0),
                                                    (0.0, 0.0, 0.6, 0.8), cov), 5 * NS + 7)
        bag.write('/zupt/odom', 'nav_msgs/msg/Odometry',
                  make_odometry(6 * NS, 'odom', 'base_link', (4.0, 5.0, 6.0), (0, 0, 0, 1),
                                cov, (0.5, -0.25, 0.0), (0.0, 0.0, 0.1), 2 * cov), 6 * NS)
        bag.write('/zupt/stance', 'std_msgs/msg/Bool', make_bool(True), 7 * NS)
        with pytest.raises(BagError, match="'/zupt/stance' already carries std_msgs/msg/Bool"):
            bag.write('/zupt/stance', 'nav_msgs/msg/Odometry', None, 8 * NS)
        assert bag.message_count == 3
    with AnyReader([path]) as reader:
        msgs = {c.topic: (t, reader.deserialize(raw, c.msgtype))
                for c, t, raw in reader.messages()}
    t_ns, pose = msgs['/zupt/pose']
    assert t_ns == 5 * NS + 7 and pose.header.stamp.nanosec == 7 and pose.header.frame_id == 'odom'
    assert pose.pose.pose.position.y == 2.0 and pose.pose.pose.orientation.w == 0.8
    np.testing.assert_array_equal(pose.pose.covariance, cov)
    odom = msgs['/zupt/odom'][1]
    assert odom.child_frame_id == 'base_link' and odom.twist.twist.linear.y == -0.25
    assert odom.twist.twist.angular.z == 0.1
    np.testing.assert_array_equal(odom.twist.covariance, 2 * cov)
    assert msgs['/zupt/stance'][1].data is True
    with pytest.raises(ValueError, match='6x6'):
        make_pose_with_covariance_stamped(0, 'odom', (0, 0, 0), (0, 0, 0, 1), np.eye(3))
    with pytest.raises(BagError, match='already exists'):
        BagWriter(path).open()


def test_block_iteration_yields_exactly_the_streamed_messages(tmp_path):
    """ImuMessageStream.iter_blocks (the replay's fast path) gives the same samples, stamps and
    drop counts as iterating the stream message by message, repeats and reordering included."""
    rng = np.random.default_rng(3)
    n = 9000
    t = np.arange(n) * 0.0025
    t[100] = t[99]  # a repeated stamp
    order = np.arange(n)
    order[5000], order[5001] = 5001, 5000  # two messages stored out of order
    gyro, accel = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    bag = bagio.write_imu_bag(tmp_path / 'b', t[order], gyro[order], accel[order])
    one = bagio.iter_imu_messages(bag, with_stamp_ns=True)
    rows = list(one)
    blocks = bagio.iter_imu_messages(bag)
    parts = list(blocks.iter_blocks())
    stamps = np.concatenate([p[0] for p in parts])
    assert np.array_equal(stamps, np.array([r[4] for r in rows]))
    assert np.array_equal(np.concatenate([p[1] for p in parts]), np.array([r[0] for r in rows]))
    assert np.array_equal(np.concatenate([p[2] for p in parts]), np.array([r[1] for r in rows]))
    assert np.array_equal(np.concatenate([p[3] for p in parts]), np.array([r[2] for r in rows]))
    assert blocks.dropped_duplicates == one.dropped_duplicates == 1
    assert blocks.n_yielded == one.n_yielded == n - 1


def test_imu_blocks_written_one_by_one_equal_one_write_and_keep_late_custom_data(tmp_path):
    """write_imu_block appends to an open BagWriter (how zupt_import streams a CSV): three
    blocks give the bag write_imu_bag writes in one go, and custom data set after the last
    block (a count known only at the end) is in the metadata."""
    import yaml

    walk = simulate_walk(6.0, rate_hz=200.0, seed=3)
    one = write_imu_bag(tmp_path / 'one', walk.t_s, walk.gyro_rad_s, walk.accel_m_s2)
    with bagio.BagWriter(tmp_path / 'blocks', custom_data={'a': '1'}) as bag:
        for part in np.array_split(np.arange(len(walk.t_s)), 3):
            bagio.write_imu_block(bag, walk.t_s[part], walk.gyro_rad_s[part],
                                  walk.accel_m_s2[part])
        bag.set_custom_data('late', '42')
    a, b = read_imu_bag(one), read_imu_bag(tmp_path / 'blocks')
    np.testing.assert_array_equal(a.t_s, b.t_s)
    np.testing.assert_array_equal(a.gyro_rad_s, b.gyro_rad_s)
    np.testing.assert_array_equal(a.accel_m_s2, b.accel_m_s2)
    meta = yaml.safe_load((tmp_path / 'blocks' / 'metadata.yaml').read_text())
    assert meta['rosbag2_bagfile_information']['custom_data'] == {'a': '1', 'late': '42'}


def _blocks_both_ways(monkeypatch, path, topic=None, **kw):
    """The stream's blocks concatenated, read directly from the mcap chunks and through
    rosbags' message reader (``_mcap_sources`` off), and whether the direct path applied."""
    out = []
    for direct in (True, False):
        if not direct:
            monkeypatch.setattr(bagio, '_mcap_sources', lambda *a: None)
        stream = bagio.iter_imu_messages(path, topic, **kw)
        cols = list(zip(*stream.iter_blocks(), strict=True))
        out.append(([np.concatenate(c) for c in cols], stream.dropped_duplicates,
                     stream.dropped_nonfinite))
    monkeypatch.undo()
    reader = bagio._open_reader(bagio._bag_path(path))
    try:
        used = bagio._mcap_sources(reader, bagio.iter_imu_messages(path, topic).topic) is not None
    finally:
        reader.close()
    return out[0], out[1], used


def _same_blocks(a, b):
    cols_a, cols_b = a[0], b[0]
    assert len(cols_a) == len(cols_b) == 5
    for x, y in zip(cols_a, cols_b, strict=True):
        assert x.dtype == y.dtype and np.array_equal(x, y, equal_nan=x.dtype.kind == 'f')
    assert a[1:] == b[1:]


@pytest.mark.parametrize('compress', [False, True])
def test_mcap_chunks_read_directly_equal_the_rosbags_reader(tmp_path, monkeypatch, data_dir,
                                                           compress):
    """Real bags (test/data), a long walk over many chunks (uncompressed and zstd), a bag with a
    second Imu topic and another type interleaved, messages received out of stamp order,
    repeats and NaN, mixed encodings and frame ids: the same blocks, in recorded and in stamp
    order, as rosbags' reader gives, through the direct path."""
    bags = [data_dir / 'koroglu-running' / 'SensorConnectData_51_bag',
            data_dir / 'umn-dual-foot-mocap' / 'imuMeasRight_bag']
    walk = simulate_walk(40.0, rate_hz=200.0, seed=2)
    bags.append(write_imu_bag(tmp_path / 'long', walk.t_s, walk.gyro_rad_s, walk.accel_m_s2,
                              compress=compress))
    two = tmp_path / 'two'
    store = ros2_typestore()
    stamps_ns, t_s, gyro, accel = _random_imu(6000, seed=5)
    with BagWriter(two, compress=compress) as bag:
        bag.add_topic('/imu/data_raw', IMU_MSGTYPE)
        bag.add_topic('/other/imu', IMU_MSGTYPE)
        bag.add_topic('/flag', 'std_msgs/msg/Bool')
        for i in range(6000):
            raw = store.serialize_cdr(_imu_msg(stamps_ns[i], gyro[i], accel[i]), IMU_MSGTYPE)
            bag.write_serialized('/imu/data_raw', IMU_MSGTYPE, raw, int(stamps_ns[i]))
            if i % 3 == 0:
                bag.write_serialized('/other/imu', IMU_MSGTYPE, raw, int(stamps_ns[i]) + 1)
            if i % 7 == 0:
                bag.write('/flag', 'std_msgs/msg/Bool', make_bool(i % 2 == 0), int(stamps_ns[i]))
    messy = _write_messy_bag(tmp_path / 'messy')[2]
    mixed = tmp_path / 'mixed'
    with BagWriter(mixed) as bag:
        for i in range(3000):
            msg = _imu_msg(stamps_ns[i], gyro[i], accel[i], 'imu' if i % 3 else 'imu_link_2')
            data = store.serialize_cdr(msg, IMU_MSGTYPE, little_endian=bool(i % 5))
            swapped = i ^ 1 if i % 10 < 2 else i  # received out of order now and then
            bag.write_serialized('/imu', IMU_MSGTYPE, data, int(stamps_ns[swapped]))
    for path in [*bags, two, messy, mixed]:
        kw = {'topic': '/imu/data_raw'} if path == two else {}
        for order in ({'recorded_order': True, 'with_stamp_ns': True}, {}):
            direct, rosbags, used = _blocks_both_ways(monkeypatch, path, **kw, **order)
            assert used, path
            _same_blocks(direct, rosbags)
            assert direct[0][0].size > 2000


def test_overlapping_mcap_chunks_are_left_to_the_rosbags_reader(tmp_path, monkeypatch):
    """Bag times that go back by more than a chunk (a recorder's clock reset): rosbags merges
    the overlapping chunks by time; the direct path steps aside and the result is the same."""
    stamps_ns, _, gyro, accel = _random_imu(8000, seed=6)
    log = np.concatenate([np.arange(4000) * 2_000_000 + NS, np.arange(4000) * 2_000_000 + NS
                          + 1_000_000])
    path = bagio.write_imu_messages(tmp_path / 'back', stamps_ns, gyro, accel, log_times_ns=log)
    direct, rosbags, used = _blocks_both_ways(monkeypatch, path, recorded_order=True,
                                              with_stamp_ns=True)
    assert not used
    _same_blocks(direct, rosbags)
    assert not np.all(np.diff(direct[0][0]) > 0)  # merged by bag time, not stored order


@pytest.mark.parametrize(('name', 'kw'), [
    ('bag', {}), ('bag', {'compress': True}), ('bag', {'storage': 'sqlite3'}), ('walk.bag', {}),
])
def test_many_messages_written_at_once_give_the_same_bag_byte_for_byte(tmp_path, name, kw):
    """BagWriter.write_serialized_many (the replay's output bag) writes what write_serialized
    one message at a time writes: every file of the bag identical, chunk boundaries (more than
    a 1 MiB chunk of data), three topics interleaved and their counts and times included, over
    several calls."""
    stamps_ns, _, gyro, accel = _random_imu(4000, seed=8)
    ros1 = name.endswith('.bag')
    store = ros1_typestore() if ros1 else ros2_typestore()
    items = []
    for i in range(4000):
        msg = _imu_msg(stamps_ns[i], gyro[i], accel[i]) if not ros1 else None
        if msg is None:
            data = bytes(np.random.default_rng(i).bytes(300))
        else:
            data = store.serialize_cdr(msg, IMU_MSGTYPE)
        items.append(('/imu', IMU_MSGTYPE, data, int(stamps_ns[i])))
        if i % 4 == 0:
            flag = make_bool(i % 8 == 0, typestore=store)
            raw = store.serialize_ros1(flag, 'std_msgs/msg/Bool') if ros1 else (
                store.serialize_cdr(flag, 'std_msgs/msg/Bool'))
            items.append(('/flag', 'std_msgs/msg/Bool', raw, int(stamps_ns[i]) + 5))
    items.append(('/late', 'std_msgs/msg/Bool', items[1][2], 1))  # earliest time, last
    paths = {}
    for way in ('one', 'many'):
        (tmp_path / way).mkdir()
        path = tmp_path / way / name
        with BagWriter(path, **kw) as bag:
            if way == 'one':
                for item in items:
                    bag.write_serialized(*item)
            else:
                if name == 'bag' and kw.get('storage') != 'sqlite3':  # mcap: the direct path
                    assert bagio._has_mcap_writer_internals(bag._writer, bag._writer.storage)
                # in three calls (state carried over), the middle one an iterator
                third = len(items) // 3
                bag.write_serialized_many(items[:third])
                bag.write_serialized_many(iter(items[third:2 * third]))
                bag.write_serialized_many(items[2 * third:])
            assert bag.message_count == len(items)
        paths[way] = path
    files = {way: sorted(p.relative_to(path) for p in ([path] if path.is_file()
                                                       else path.iterdir()))
             for way, path in paths.items()}
    assert files['one'] == files['many']
    for rel in files['one']:
        one = (paths['one'] / rel) if paths['one'].is_dir() else paths['one']
        many = (paths['many'] / rel) if paths['many'].is_dir() else paths['many']
        assert one.read_bytes() == many.read_bytes(), rel
    assert _bag_bytes(paths['many']) > 2**20 or kw.get('compress')  # more than one chunk
