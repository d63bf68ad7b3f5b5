"""ROS bag input/output with rosbags (no ROS install needed): IMU in, any message out.

- :func:`write_imu_bag` / :func:`write_ros1_imu_bag`: ``sensor_msgs/msg/Imu`` from arrays
  (rad/s, m/s^2, sensor frame ``frame_id``; orientation not provided, REP-145);
  :func:`write_imu_messages`: messages exactly as given (any stamps, values, frame ids, order).
- :func:`read_imu_bag` -> :class:`~zupt_ros.io.datasets.ImuRecording` (header stamps, not receive
  time) and :func:`iter_imu_messages`, a streaming reader in stamp order, or in recorded order
  with nothing dropped (``recorded_order=True``: what zupt_replay feeds its input gate).
- :class:`BagWriter`: a small writer for other message types, with builders for
  ``geometry_msgs/msg/PoseWithCovarianceStamped``, ``nav_msgs/msg/Odometry`` and
  ``std_msgs/msg/Bool``.

ROS 2 bags are directories (mcap or sqlite3 storage); paths ending in ``.bag`` are ROS 1.
Every failure to read a bag raises :class:`BagError` (a ValueError) with a one-line message.

Speed: Imu messages are encoded and decoded with numpy on their fixed CDR / ROS 1 layout (the
rosbags serializer is the fallback for anything unusual, e.g. big-endian CDR); tests check the
fast path byte-for-byte against the rosbags serializer. Indexed ROS 2 mcap bags are read
straight from their chunks (`_mcap_sources`: rosbags' index, decompression and checks, the
records parsed with numpy), in the order rosbags' reader yields them; anything else (sqlite3,
ROS 1, unindexed or time-overlapping chunks, per-message compression) goes through that reader.
"""

from __future__ import annotations

import dataclasses
import math
import struct
from collections import defaultdict
from collections.abc import Iterator, Mapping, Sequence
from functools import cache
from io import BytesIO
from pathlib import Path
from typing import NamedTuple

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Ros2Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.rosbag2.storage_mcap import McapReader, McapWriter
from rosbags.rosbag2.storage_mcap import decompress as mcap_decompress
from rosbags.typesys import Stores, get_typestore

from zupt_ros.io.cdr import N_IMU_DOUBLES as _N_IMU_DOUBLES
from zupt_ros.io.cdr import cdr_doubles_offset
from zupt_ros.io.datasets import ImuRecording

__all__ = [
    'BAG_STORAGES',
    'IMU_MSGTYPE',
    'BagError',
    'BagWriter',
    'ImuMessageStream',
    'iter_imu_messages',
    'list_imu_topics',
    'list_topics',
    'make_bool',
    'make_odometry',
    'make_pose_with_covariance_stamped',
    'read_imu_bag',
    'ros1_typestore',
    'ros2_typestore',
    'write_imu_bag',
    'write_recording_bag',
    'write_walk_bag',
    'write_ros1_imu_bag',
]

IMU_MSGTYPE = 'sensor_msgs/msg/Imu'
BAG_STORAGES = ('mcap', 'sqlite3')
_ROS1_MAGIC = b'#ROSBAG V2.0\n'
_BATCH = 4096
_NS_PER_S = 1_000_000_000


class BagError(ValueError):
    """A bag cannot be read or written as asked (missing, corrupt, wrong topic or type...)."""


@cache
def ros2_typestore():
    """The ROS 2 Jazzy typestore (message classes: ``ros2_typestore().types[name]``)."""
    return get_typestore(Stores.ROS2_JAZZY)


@cache
def ros1_typestore():
    """The ROS 1 Noetic typestore, for ``.bag`` files."""
    return get_typestore(Stores.ROS1_NOETIC)


def _is_ros1_path(path: Path) -> bool:
    return path.suffix == '.bag'


# ---------------------------------------------------------------------------------------------
# Time stamps
# ---------------------------------------------------------------------------------------------


def _offset_ns(stamp_offset_s: float) -> int:
    """Offset in integer ns, exact for the float's whole seconds (no 1e9 * epoch rounding)."""
    if not math.isfinite(stamp_offset_s):
        raise ValueError(f'stamp_offset_s must be finite, got {stamp_offset_s!r}')
    whole_s = math.floor(stamp_offset_s)
    return whole_s * _NS_PER_S + round((stamp_offset_s - whole_s) * 1e9)


def _stamps_ns(t_s: np.ndarray, stamp_offset_s: float, *, ros1: bool) -> np.ndarray:
    """int64 ns = round(t_s * 1e9) + offset; checked against the header's sec field range."""
    t_s = np.asarray(t_s, dtype=np.float64)
    if t_s.ndim != 1 or t_s.size == 0:
        raise ValueError(f't_s must be a non-empty 1-D array, got shape {t_s.shape}')
    if not np.isfinite(t_s).all():
        raise ValueError('t_s holds non-finite values')
    stamps_ns = np.rint(t_s * 1e9).astype(np.int64) + np.int64(_offset_ns(stamp_offset_s))
    max_sec = 2**32 - 1 if ros1 else 2**31 - 1
    if stamps_ns.min() < 0 or stamps_ns.max() // _NS_PER_S > max_sec:
        raise ValueError(
            'header stamps must lie in [0, 2^31) s (ROS 2) or [0, 2^32) s (ROS 1); '
            'use stamp_offset_s to shift them'
        )
    return stamps_ns


def _ns_to_s(stamps_ns: np.ndarray) -> np.ndarray:
    """int64 ns -> float64 s, correctly rounded (ns / 1e9) below 2^53 ns (104 days), else
    whole seconds plus the fraction (epoch stamps: float64 resolves ~0.2 us there)."""
    stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
    small = np.abs(stamps_ns) < 2**53
    t_s = stamps_ns.astype(np.float64) / 1e9
    if not small.all():
        big = stamps_ns[~small]
        t_s[~small] = (big // _NS_PER_S).astype(np.float64) + (big % _NS_PER_S) / 1e9
    return t_s


def _ns_to_s_scalar(stamp_ns: int) -> float:
    """As :func:`_ns_to_s` for one Python int (bit-identical results)."""
    if abs(stamp_ns) < 2**53:
        return float(stamp_ns) / 1e9
    return float(stamp_ns // _NS_PER_S) + (stamp_ns % _NS_PER_S) / 1e9


def _stamp_to_ns(stamp) -> int:
    return int(stamp.sec) * _NS_PER_S + int(stamp.nanosec)


# ---------------------------------------------------------------------------------------------
# Fixed-layout Imu encoding / decoding
# ---------------------------------------------------------------------------------------------


def _cov9(cov, label: str) -> np.ndarray:
    """A 9-element row-major covariance from None (zeros = unknown), (9,), (3, 3) or (3,) diag."""
    if cov is None:
        return np.zeros(9)
    arr = np.asarray(cov, dtype=np.float64)
    if arr.shape == (3,):
        arr = np.diag(arr)
    if arr.size != 9 or arr.ndim not in (1, 2) or (arr.ndim == 2 and arr.shape != (3, 3)):
        raise ValueError(f'{label} must be 9 values, a 3x3 matrix or 3 variances; got {arr.shape}')
    arr = arr.reshape(9)
    if not np.isfinite(arr).all():
        raise ValueError(f'{label} holds non-finite values')
    return arr


def _imu_doubles(gyro, accel, av_cov, la_cov) -> np.ndarray:
    """(N, 37) float64 payload: orientation (0,0,0,1) with covariance[0] = -1 (REP-145: not
    provided), angular velocity + covariance, linear acceleration + covariance."""
    n = gyro.shape[0]
    doubles = np.zeros((n, _N_IMU_DOUBLES))
    doubles[:, 3] = 1.0
    doubles[:, 4] = -1.0
    doubles[:, 13:16] = gyro
    doubles[:, 16:25] = av_cov
    doubles[:, 25:28] = accel
    doubles[:, 28:37] = la_cov
    return doubles


def _pack_stamp_and_frame(buf, stamps_ns, fid: bytes, sec_dtype: str) -> None:
    """Write header stamp (sec, nanosec) at bytes 4-12 and the frame id string (uint32 length +
    bytes) from byte 12 of every row: the layout both ROS 2 CDR and ROS 1 share there."""
    n = stamps_ns.shape[0]
    sec = (stamps_ns // _NS_PER_S).astype(sec_dtype)
    nsec = (stamps_ns % _NS_PER_S).astype('<u4')
    buf[:, 4:8] = sec.view(np.uint8).reshape(n, 4)
    buf[:, 8:12] = nsec.view(np.uint8).reshape(n, 4)
    buf[:, 12:16] = np.frombuffer(np.uint32(len(fid)).astype('<u4').tobytes(), np.uint8)
    buf[:, 16 : 16 + len(fid)] = np.frombuffer(fid, np.uint8)


def _encode_imu_cdr(stamps_ns, doubles, frame_id: str) -> np.ndarray:
    """(N, L) uint8 little-endian CDR ``sensor_msgs/msg/Imu`` messages, identical to rosbags'
    serialize_cdr output."""
    fid = frame_id.encode('utf-8') + b'\x00'
    off = cdr_doubles_offset(len(fid))
    n = stamps_ns.shape[0]
    buf = np.zeros((n, 4 + off + 8 * _N_IMU_DOUBLES), dtype=np.uint8)
    buf[:, 1] = 1  # CDR_LE encapsulation
    _pack_stamp_and_frame(buf, stamps_ns, fid, '<i4')
    buf[:, 4 + off :] = doubles.astype('<f8').view(np.uint8).reshape(n, -1)
    return buf


def _encode_imu_ros1(stamps_ns, doubles, frame_id: str) -> np.ndarray:
    """(N, L) uint8 ROS 1 ``sensor_msgs/Imu`` messages (seq = 0), as rosbags serialize_ros1."""
    fid = frame_id.encode('utf-8')
    n = stamps_ns.shape[0]
    buf = np.zeros((n, 16 + len(fid) + 8 * _N_IMU_DOUBLES), dtype=np.uint8)
    _pack_stamp_and_frame(buf, stamps_ns, fid, '<u4')
    buf[:, 16 + len(fid) :] = doubles.astype('<f8').view(np.uint8).reshape(n, -1)
    return buf


class _Decoded(NamedTuple):
    stamps_ns: np.ndarray  # (n,) int64
    doubles: np.ndarray  # (n, 37) float64
    frame_ids: np.ndarray  # (n,) object (str)


def _decode_fixed(raws: Sequence[bytes] | np.ndarray, ros1: bool, fallback) -> _Decoded:
    """Decode Imu messages with numpy where the layout is the plain one, else via ``fallback``
    (a callable raw -> (stamp_ns, doubles(37,), frame_id)). ``raws``: the messages, or an
    (n, L) uint8 array of n messages of L bytes each."""
    rows = raws if isinstance(raws, np.ndarray) else None
    n = len(raws)
    stamps_ns = np.empty(n, dtype=np.int64)
    doubles = np.empty((n, _N_IMU_DOUBLES))
    frame_ids = np.empty(n, dtype=object)
    if rows is not None:
        lengths = np.full(n, rows.shape[1], dtype=np.int64)
    else:
        lengths = np.fromiter((len(r) for r in raws), dtype=np.int64, count=n)
    short = lengths < 16
    heads = np.zeros((n, 16), dtype=np.uint8)
    ok_idx = np.flatnonzero(~short)
    if ok_idx.size and rows is not None:
        heads[ok_idx] = rows[ok_idx, :16]
    elif ok_idx.size:
        heads[ok_idx] = np.frombuffer(
            b''.join(bytes(raws[i][:16]) for i in ok_idx), np.uint8
        ).reshape(-1, 16)
    strlen = heads[:, 12:16].copy().view('<u4').ravel().astype(np.int64)
    if ros1:
        expected = 16 + strlen + 8 * _N_IMU_DOUBLES
        plain = ~short & (lengths == expected)
        dbl_off = 16 + strlen
        str_len = strlen
    else:
        dbl_off = 4 + ((12 + strlen + 7) & ~7)
        expected = dbl_off + 8 * _N_IMU_DOUBLES
        plain = ~short & (heads[:, 0] == 0) & (heads[:, 1] == 1) & (lengths == expected)
        plain &= strlen >= 1
        str_len = strlen - 1  # drop the NUL
    for length in np.unique(strlen[plain]):
        idx = np.flatnonzero(plain & (strlen == length))
        if rows is not None:
            arr = rows if idx.size == n else rows[idx]
        else:
            arr = np.frombuffer(b''.join(raws[i] for i in idx), np.uint8).reshape(idx.size, -1)
        sec_dtype = '<u4' if ros1 else '<i4'
        sec = arr[:, 4:8].copy().view(sec_dtype).ravel().astype(np.int64)
        nsec = arr[:, 8:12].copy().view('<u4').ravel().astype(np.int64)
        stamps_ns[idx] = sec * _NS_PER_S + nsec
        o = int(dbl_off[idx[0]])
        doubles[idx] = arr[:, o : o + 8 * _N_IMU_DOUBLES].copy().view('<f8')
        s = int(str_len[idx[0]])
        names = arr[:, 16 : 16 + s]
        if (names == names[0]).all():
            frame_ids[idx] = bytes(names[0]).decode('utf-8', 'replace')
        else:
            frame_ids[idx] = [bytes(row).decode('utf-8', 'replace') for row in names]
    for i in np.flatnonzero(~plain):
        stamps_ns[i], doubles[i], frame_ids[i] = fallback(
            raws[i] if rows is None else rows[i].tobytes())
    return _Decoded(stamps_ns, doubles, frame_ids)


def _generic_fields(msg) -> tuple[int, np.ndarray, str]:
    """(stamp_ns, doubles(37,), frame_id) of a deserialized Imu message object."""
    d = np.empty(_N_IMU_DOUBLES)
    o = msg.orientation
    d[0:4] = (o.x, o.y, o.z, o.w)
    d[4:13] = msg.orientation_covariance
    w, a = msg.angular_velocity, msg.linear_acceleration
    d[13:16] = (w.x, w.y, w.z)
    d[16:25] = msg.angular_velocity_covariance
    d[25:28] = (a.x, a.y, a.z)
    d[28:37] = msg.linear_acceleration_covariance
    return _stamp_to_ns(msg.header.stamp), d, str(msg.header.frame_id)


# ---------------------------------------------------------------------------------------------
# Generic writer
# ---------------------------------------------------------------------------------------------


class BagWriter:
    """Write messages of any known type to a new bag; a context manager.

    ``path`` ending in ``.bag`` writes ROS 1 (lz4 chunks when compress=True); otherwise a ROS 2
    bag directory with ``storage`` 'mcap' (the default; zstd chunk compression when
    compress=True) or 'sqlite3' (zstd per message). Messages are objects of
    ``writer.typestore.types[name]`` (see the ``make_*`` builders); ``t_ns`` is the bag
    (receive) time in ns.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        storage: str | None = None,
        compress: bool = False,
        custom_data: Mapping[str, str] | None = None,
    ) -> None:
        self.path = Path(path)
        self.ros1 = _is_ros1_path(self.path)
        if self.ros1 and storage is not None:
            raise ValueError(f'storage {storage!r} applies to ROS 2 bags; {self.path} is ROS 1')
        if storage is not None and storage not in BAG_STORAGES:
            raise ValueError(f'storage must be one of {BAG_STORAGES}, got {storage!r}')
        self.storage = 'ros1' if self.ros1 else (storage or 'mcap')
        self.compress = bool(compress)
        self.custom_data = dict(custom_data or {})
        self.typestore = ros1_typestore() if self.ros1 else ros2_typestore()
        self._writer = None
        self._connections: dict[str, object] = {}
        self._types: dict[str, str] = {}
        self.message_count = 0

    def open(self) -> BagWriter:
        """Create the bag; refuses an existing path."""
        if self.path.exists():
            raise BagError(f'output bag already exists: {self.path}')
        if not self.path.parent.is_dir():
            raise BagError(f'output directory does not exist: {self.path.parent}')
        if self.ros1:
            writer = Ros1Writer(self.path)
            if self.compress:
                writer.set_compression(Ros1Writer.CompressionFormat.LZ4)
        else:
            plugin = StoragePlugin.MCAP if self.storage == 'mcap' else StoragePlugin.SQLITE3
            writer = Ros2Writer(self.path, version=9, storage_plugin=plugin)
            if self.compress:
                # mcap: zstd chunks (standard, read by ros2 bag); sqlite3: zstd per message.
                mcap = self.storage == 'mcap'
                mode = CompressionMode.STORAGE if mcap else CompressionMode.MESSAGE
                writer.set_compression(mode, CompressionFormat.ZSTD)
            for key, value in self.custom_data.items():
                writer.set_custom_data(str(key), str(value))
        try:
            writer.open()
        except OSError as err:
            raise BagError(f'cannot create bag {self.path}: {err.strerror or err}') from None
        self._writer = writer
        return self

    def _connection(self, topic: str, msgtype: str):
        if self._writer is None:
            raise BagError('BagWriter is not open')
        known = self._types.get(topic)
        if known is None:
            if msgtype not in self.typestore.types:
                raise BagError(f'unknown message type {msgtype!r}')
            self._connections[topic] = self._writer.add_connection(
                topic, msgtype, typestore=self.typestore
            )
            self._types[topic] = msgtype
        elif known != msgtype:
            raise BagError(f'topic {topic!r} already carries {known}, cannot write {msgtype}')
        return self._connections[topic]

    def add_topic(self, topic: str, msgtype_name: str) -> None:
        """Declare a topic before (or without) writing to it."""
        self._connection(topic, msgtype_name)

    def write(self, topic: str, msgtype_name: str, msg, t_ns: int) -> None:
        """Serialize ``msg`` (a typestore message object) and write it at bag time ``t_ns``."""
        conn = self._connection(topic, msgtype_name)
        if self.ros1:
            data = self.typestore.serialize_ros1(msg, msgtype_name)
        else:
            data = self.typestore.serialize_cdr(msg, msgtype_name)
        self._writer.write(conn, int(t_ns), data)
        self.message_count += 1

    def write_serialized(self, topic: str, msgtype_name: str, data, t_ns: int) -> None:
        """Write already-serialized bytes (CDR for ROS 2, ROS 1 wire format for .bag)."""
        conn = self._connection(topic, msgtype_name)
        self._writer.write(conn, int(t_ns), data)
        self.message_count += 1

    def write_serialized_many(self, items) -> None:
        """`write_serialized` for each (topic, msgtype_name, data, t_ns) of ``items``, in order:
        the same bag byte for byte. Into mcap, each message is one record appended to the open
        chunk (what rosbags' `McapWriter.write` does, without its per-record buffers)."""
        writer = self._writer
        storage = getattr(writer, 'storage', None)
        if (not isinstance(storage, McapWriter)
                or writer.compression_mode == CompressionMode.MESSAGE
                or not _has_mcap_writer_internals(writer, storage)):
            for topic, msgtype_name, data, t_ns in items:
                self.write_serialized(topic, msgtype_name, data, t_ns)
            return
        pack = _MCAP_MESSAGE_HEAD.pack
        close_chunk = (_close_mcap_chunk if all(hasattr(storage, a) for a in (
            'compressor', 'compression', 'bio', 'chunks')) else type(storage).close_chunk)
        limit, written = 2**20, 0
        cids: dict[str, tuple[str, int]] = {}  # topic -> (msgtype, channel id)
        per_cid: dict[int, int] = {}  # messages written per channel id
        lo, hi = storage.message_start_time, storage.message_end_time  # the bag's times
        chunk = storage.chunk
        c_lo, c_hi = chunk.message_start_time, chunk.message_end_time  # the open chunk's
        parts, index = [], chunk.msgs
        offset = chunk.bio.tell()

        def flush():  # the pending records and times into rosbags' chunk
            chunk.bio.write(b''.join(parts))
            parts.clear()
            chunk.message_start_time, chunk.message_end_time = c_lo, c_hi

        try:
            for topic, msgtype_name, data, t_ns in items:
                known = cids.get(topic)
                if known is None or known[0] != msgtype_name:
                    flush()  # a new connection may write its records into the chunk
                    known = cids[topic] = (msgtype_name,
                                           self._connection(topic, msgtype_name).id)
                    offset = chunk.bio.tell()
                cid = known[1]
                t = int(t_ns)
                if t < c_lo:
                    c_lo = t
                if t > c_hi:
                    c_hi = t
                index[cid].append((t, offset))
                parts.append(pack(0x05, 22 + len(data), cid, 0, t, t))
                parts.append(data)
                offset += 31 + len(data)
                per_cid[cid] = per_cid.get(cid, 0) + 1
                written += 1
                if offset > limit:
                    flush()
                    lo, hi = min(lo, c_lo), max(hi, c_hi)
                    close_chunk(storage)
                    chunk = storage.chunk
                    c_lo, c_hi = chunk.message_start_time, chunk.message_end_time
                    index, offset = chunk.msgs, chunk.bio.tell()
        finally:  # also after an error: what was written is in the bag's state
            flush()
            storage.message_start_time = min(lo, c_lo)
            storage.message_end_time = max(hi, c_hi)
            counts, stats = writer.counts, storage.channel_stats
            for cid, k in per_cid.items():
                counts[cid] += k
                stats[cid] += k
            if written:
                writer.min_timestamp = min(writer.min_timestamp, storage.message_start_time)
                writer.max_timestamp = max(writer.max_timestamp, storage.message_end_time)
        self.message_count += written

    def set_custom_data(self, key: str, value: str) -> None:
        """A metadata key of a ROS 2 bag (written at `close`; ROS 1 bags have none)."""
        self.custom_data[str(key)] = str(value)
        if self._writer is not None and not self.ros1:
            self._writer.set_custom_data(str(key), str(value))

    def close(self) -> None:
        """Finish the bag (index, metadata)."""
        if self._writer is not None:
            writer, self._writer = self._writer, None
            writer.close()

    def __enter__(self) -> BagWriter:
        return self.open()

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()


def _header(typestore, stamp_ns: int, frame_id: str):
    types = typestore.types
    stamp = types['builtin_interfaces/msg/Time'](
        sec=int(stamp_ns) // _NS_PER_S, nanosec=int(stamp_ns) % _NS_PER_S
    )
    header_cls = types['std_msgs/msg/Header']
    if 'seq' in {f.name for f in dataclasses.fields(header_cls)}:
        return header_cls(seq=0, stamp=stamp, frame_id=frame_id)
    return header_cls(stamp=stamp, frame_id=frame_id)


def _cov36(cov, label: str) -> np.ndarray:
    arr = np.zeros(36) if cov is None else np.asarray(cov, dtype=np.float64).reshape(-1)
    if arr.size != 36:
        raise ValueError(f'{label} must be a 6x6 (36-value row-major) matrix, got {arr.size}')
    return np.ascontiguousarray(arr)


def _pose(typestore, position_m, orientation_xyzw):
    types = typestore.types
    px, py, pz = (float(v) for v in position_m)
    qx, qy, qz, qw = (float(v) for v in orientation_xyzw)
    return types['geometry_msgs/msg/Pose'](
        position=types['geometry_msgs/msg/Point'](x=px, y=py, z=pz),
        orientation=types['geometry_msgs/msg/Quaternion'](x=qx, y=qy, z=qz, w=qw),
    )


def make_pose_with_covariance_stamped(
    stamp_ns: int,
    frame_id: str,
    position_m,
    orientation_xyzw,
    covariance=None,
    *,
    typestore=None,
):
    """``geometry_msgs/msg/PoseWithCovarianceStamped``; covariance 6x6 row-major over
    (x, y, z, rot x, rot y, rot z), m^2 and rad^2 (zeros when None)."""
    ts = typestore or ros2_typestore()
    types = ts.types
    return types['geometry_msgs/msg/PoseWithCovarianceStamped'](
        header=_header(ts, stamp_ns, frame_id),
        pose=types['geometry_msgs/msg/PoseWithCovariance'](
            pose=_pose(ts, position_m, orientation_xyzw),
            covariance=_cov36(covariance, 'covariance'),
        ),
    )


def make_odometry(
    stamp_ns: int,
    frame_id: str,
    child_frame_id: str,
    position_m,
    orientation_xyzw,
    pose_covariance=None,
    linear_velocity_m_s=(0.0, 0.0, 0.0),
    angular_velocity_rad_s=(0.0, 0.0, 0.0),
    twist_covariance=None,
    *,
    typestore=None,
):
    """``nav_msgs/msg/Odometry``: pose in ``frame_id``, twist in ``child_frame_id`` (REP-105);
    velocities m/s and rad/s, covariances 6x6 row-major (zeros when None)."""
    ts = typestore or ros2_typestore()
    types = ts.types
    vec = types['geometry_msgs/msg/Vector3']
    vx, vy, vz = (float(v) for v in linear_velocity_m_s)
    wx, wy, wz = (float(v) for v in angular_velocity_rad_s)
    return types['nav_msgs/msg/Odometry'](
        header=_header(ts, stamp_ns, frame_id),
        child_frame_id=child_frame_id,
        pose=types['geometry_msgs/msg/PoseWithCovariance'](
            pose=_pose(ts, position_m, orientation_xyzw),
            covariance=_cov36(pose_covariance, 'pose_covariance'),
        ),
        twist=types['geometry_msgs/msg/TwistWithCovariance'](
            twist=types['geometry_msgs/msg/Twist'](
                linear=vec(x=vx, y=vy, z=vz), angular=vec(x=wx, y=wy, z=wz)
            ),
            covariance=_cov36(twist_covariance, 'twist_covariance'),
        ),
    )


def make_bool(value: bool, *, typestore=None):
    """``std_msgs/msg/Bool``."""
    ts = typestore or ros2_typestore()
    return ts.types['std_msgs/msg/Bool'](data=bool(value))


# ---------------------------------------------------------------------------------------------
# Imu bag writing
# ---------------------------------------------------------------------------------------------


def _imu_arrays(t_s, gyro_rad_s, accel_m_s2):
    gyro = np.asarray(gyro_rad_s, dtype=np.float64)
    accel = np.asarray(accel_m_s2, dtype=np.float64)
    n = np.asarray(t_s).shape[0] if np.ndim(t_s) == 1 else -1
    for label, arr in (('gyro_rad_s', gyro), ('accel_m_s2', accel)):
        if arr.shape != (n, 3):
            raise ValueError(f'{label} must have shape (N, 3) matching t_s, got {arr.shape}')
        if not np.isfinite(arr).all():
            raise ValueError(f'{label} holds non-finite values')
    return gyro, accel


def write_imu_bag(
    path: str | Path,
    t_s,
    gyro_rad_s,
    accel_m_s2,
    *,
    topic: str = '/imu/data_raw',
    frame_id: str = 'imu_link',
    storage: str | None = None,
    angular_velocity_covariance=None,
    linear_acceleration_covariance=None,
    compress: bool = False,
    stamp_offset_s: float = 0.0,
    custom_data: Mapping[str, str] | None = None,
) -> Path:
    """Write ``sensor_msgs/msg/Imu`` messages to a new bag and return its path.

    Header stamp and bag time = t_s + stamp_offset_s, rounded to the ns. Angular velocity in
    rad/s and linear acceleration (specific force) in m/s^2, sensor frame ``frame_id``;
    orientation not provided (orientation_covariance[0] = -1, REP-145); covariances as given
    ((9,), (3, 3) or (3,) variances) else zeros (= unknown). ``storage``: 'mcap' (default) or
    'sqlite3'. A path ending in ``.bag`` writes ROS 1 (see :func:`write_ros1_imu_bag`).
    """
    path = Path(path)
    with BagWriter(path, storage=storage, compress=compress, custom_data=custom_data) as bag:
        write_imu_block(bag, t_s, gyro_rad_s, accel_m_s2, topic=topic, frame_id=frame_id,
                        stamp_offset_s=stamp_offset_s,
                        angular_velocity_covariance=angular_velocity_covariance,
                        linear_acceleration_covariance=linear_acceleration_covariance)
    return path


def write_imu_block(
    bag: BagWriter,
    t_s,
    gyro_rad_s,
    accel_m_s2,
    *,
    topic: str = '/imu/data_raw',
    frame_id: str = 'imu_link',
    stamp_offset_s: float = 0.0,
    angular_velocity_covariance=None,
    linear_acceleration_covariance=None,
) -> None:
    """Append one block of ``sensor_msgs/msg/Imu`` messages to an open `BagWriter` (the
    message layout of :func:`write_imu_bag`); call once per block to write a recording of any
    length with memory bounded by the block size."""
    gyro, accel = _imu_arrays(t_s, gyro_rad_s, accel_m_s2)
    stamps_ns = _stamps_ns(t_s, stamp_offset_s, ros1=bag.ros1)
    doubles = _imu_doubles(
        gyro,
        accel,
        _cov9(angular_velocity_covariance, 'angular_velocity_covariance'),
        _cov9(linear_acceleration_covariance, 'linear_acceleration_covariance'),
    )
    encode = _encode_imu_ros1 if bag.ros1 else _encode_imu_cdr
    for start in range(0, stamps_ns.size, _BATCH):
        stop = start + _BATCH
        buf = encode(stamps_ns[start:stop], doubles[start:stop], frame_id)
        for row, stamp in zip(buf, stamps_ns[start:stop].tolist(), strict=True):
            bag.write_serialized(topic, IMU_MSGTYPE, row.tobytes(), stamp)


def write_imu_messages(
    path: str | Path,
    stamps_ns,
    gyro_rad_s,
    accel_m_s2,
    *,
    frame_ids=None,
    log_times_ns=None,
    topic: str = '/imu/data_raw',
    storage: str | None = None,
) -> Path:
    """Write ``sensor_msgs/msg/Imu`` messages exactly as given, in the given order (ROS 2 bag):
    header stamps ``stamps_ns`` (int ns, any value whose seconds fit the int32 sec field: zero,
    negative, repeated, out of order), values as given (NaN / inf too), ``frame_ids`` one per
    message (default 'imu_link'), bag (receive) times ``log_times_ns`` (default 1 ms apart from
    1 s, in message order). For recordings of misbehaving drivers and tests of the input rules.
    """
    stamps = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
    n = stamps.size
    gyro = np.asarray(gyro_rad_s, dtype=np.float64).reshape(n, 3)
    accel = np.asarray(accel_m_s2, dtype=np.float64).reshape(n, 3)
    frames = ['imu_link'] * n if frame_ids is None else [str(f) for f in frame_ids]
    if len(frames) != n:
        raise ValueError(f'frame_ids must have {n} entries, got {len(frames)}')
    log = (_NS_PER_S + np.arange(n, dtype=np.int64) * 1_000_000 if log_times_ns is None
           else np.asarray(log_times_ns, dtype=np.int64).reshape(n))
    if n and (log.min() < 0 or not -(2**31) <= stamps.min() // _NS_PER_S
              or stamps.max() // _NS_PER_S >= 2**31):
        raise ValueError('log times must be >= 0 and stamps within the int32 seconds range')
    doubles = _imu_doubles(gyro, accel, np.zeros(9), np.zeros(9))
    raws = [b''] * n
    frame_arr = np.array(frames, dtype=object)
    for name in set(frames):
        idx = np.flatnonzero(frame_arr == name)
        buf = _encode_imu_cdr(stamps[idx], doubles[idx], name)
        for i, row in zip(idx.tolist(), buf, strict=True):
            raws[i] = row.tobytes()
    with BagWriter(path, storage=storage) as bag:
        bag.add_topic(topic, IMU_MSGTYPE)
        for raw, t_ns in zip(raws, log.tolist(), strict=True):
            bag.write_serialized(topic, IMU_MSGTYPE, raw, t_ns)
    return Path(path)


def write_ros1_imu_bag(path: str | Path, t_s, gyro_rad_s, accel_m_s2, **kw) -> Path:
    """As :func:`write_imu_bag` for a ROS 1 bag file (``path`` must end in ``.bag``)."""
    path = Path(path)
    if not _is_ros1_path(path):
        raise ValueError(f'a ROS 1 bag path must end in .bag, got {path}')
    return write_imu_bag(path, t_s, gyro_rad_s, accel_m_s2, **kw)


def write_recording_bag(path: str | Path, rec: ImuRecording, **kw) -> Path:
    """Write an :class:`ImuRecording` with :func:`write_imu_bag`."""
    return write_imu_bag(path, rec.t_s, rec.gyro_rad_s, rec.accel_m_s2, **kw)


# ---------------------------------------------------------------------------------------------
# Reading
# ---------------------------------------------------------------------------------------------


def _bag_path(path: str | Path) -> Path:
    """Validate a bag path: a ROS 1 ``.bag`` file or a ROS 2 directory with metadata.yaml
    (a storage file inside such a directory is accepted too)."""
    path = Path(path)
    if not path.exists():
        raise BagError(f'bag not found: {path}')
    if path.is_dir():
        if _is_ros1_path(path):
            raise BagError(
                f'{path} is a directory ending in .bag: rosbags reads such paths as ROS 1 '
                'files; rename the ROS 2 bag directory'
            )
        if not (path / 'metadata.yaml').is_file():
            raise BagError(
                f'not a ROS 2 bag: directory {path} has no metadata.yaml '
                '(ROS 1 bags are files ending in .bag)'
            )
        return path
    if _is_ros1_path(path):
        with path.open('rb') as fh:
            magic = fh.read(len(_ROS1_MAGIC))
        if magic != _ROS1_MAGIC:
            raise BagError(f'not a ROS 1 bag (bad file header): {path}')
        return path
    if path.suffix in ('.mcap', '.db3') and (path.parent / 'metadata.yaml').is_file():
        return path.parent
    raise BagError(
        f'not a bag: {path} (ROS 2 bags are directories with metadata.yaml, ROS 1 bags are '
        'files ending in .bag)'
    )


def _open_reader(path: Path) -> AnyReader:
    reader = AnyReader([path], default_typestore=ros2_typestore())
    try:
        reader.open()
    except Exception as err:  # rosbags raises many kinds for damaged files
        detail = _describe(err)
        raise BagError(f'cannot read bag {path}: corrupt or truncated ({detail})') from None
    return reader


def _describe(err: BaseException) -> str:
    text = ' '.join(str(a) for a in err.args) if err.args else ''
    return f'{type(err).__name__}: {text}'.strip().rstrip(':').replace('\n', ' ')


def _topics_of(reader: AnyReader) -> dict[str, str]:
    return {c.topic: c.msgtype for c in reader.connections}


def list_topics(path: str | Path) -> dict[str, str]:
    """All topics of a bag and their message types."""
    bag = _bag_path(path)
    reader = _open_reader(bag)
    try:
        return dict(sorted(_topics_of(reader).items()))
    finally:
        reader.close()


def list_imu_topics(path: str | Path) -> list[str]:
    """Sorted names of the ``sensor_msgs/msg/Imu`` topics of a bag."""
    return [t for t, m in list_topics(path).items() if m == IMU_MSGTYPE]


def _select_topic(reader: AnyReader, bag: Path, topic: str | None):
    """The connections of the requested (or the only) Imu topic; BagError otherwise."""
    topics = _topics_of(reader)
    imu_topics = sorted(t for t, m in topics.items() if m == IMU_MSGTYPE)
    if topic is None:
        if not imu_topics:
            listed = ', '.join(f'{t} ({m})' for t, m in sorted(topics.items())) or 'none'
            raise BagError(f'no {IMU_MSGTYPE} topic in bag {bag} (topics: {listed})')
        if len(imu_topics) > 1:
            raise BagError(
                f'bag {bag} has {len(imu_topics)} {IMU_MSGTYPE} topics, choose one: '
                + ', '.join(imu_topics)
            )
        topic = imu_topics[0]
    elif topic not in topics:
        raise BagError(
            f'topic {topic!r} not in bag {bag} (Imu topics: {", ".join(imu_topics) or "none"})'
        )
    elif topics[topic] != IMU_MSGTYPE:
        raise BagError(f'topic {topic!r} has type {topics[topic]}, not {IMU_MSGTYPE}')
    conns = [c for c in reader.connections if c.topic == topic]
    if sum(c.msgcount for c in conns) == 0:
        raise BagError(f'topic {topic!r} in bag {bag} has no messages')
    return topic, conns


def _decoded_batches(reader: AnyReader, bag: Path, topic: str, conns) -> Iterator[_Decoded]:
    """Decode the topic's messages in bag order, in batches."""
    ros1 = not reader.is2

    def fallback(raw):
        try:
            msg = reader.deserialize(bytes(raw), IMU_MSGTYPE)
        except Exception as err:
            raise BagError(
                f'cannot decode a message on {topic} in {bag}: {_describe(err)}'
            ) from None
        return _generic_fields(msg)

    raws: list[bytes] = []
    n_read = 0
    try:
        sources = _mcap_sources(reader, topic)
        if sources is not None:
            for batch in _rebatched(_mcap_decoded(sources, bag, ros1, fallback)):
                n_read += batch.stamps_ns.size
                if batch.stamps_ns.size < _BATCH:  # the last: after the count check
                    raws = batch
                    break
                yield batch
        else:
            for _conn, _t, raw in reader.messages(connections=conns):
                raws.append(raw)
                if len(raws) >= _BATCH:
                    n_read += len(raws)
                    yield _decode_fixed(raws, ros1, fallback)
                    raws = []
            n_read += len(raws)
    except BagError:
        raise
    except Exception as err:
        raise BagError(f'cannot read bag {bag}: corrupt or truncated ({_describe(err)})') from None
    # A damaged record can be skipped silently by the storage reader: the index's count of the
    # topic's messages (when the bag has one) must match what was read.
    expected = sum(int(getattr(c, 'msgcount', 0) or 0) for c in conns)
    if expected and n_read != expected:
        raise BagError(f'bag {bag} is corrupt: its index lists {expected} messages on {topic}, '
                       f'{n_read} could be read')
    if isinstance(raws, _Decoded):
        if raws.stamps_ns.size:
            yield raws
    elif raws:
        yield _decode_fixed(raws, ros1, fallback)


def _rebatched(parts: Iterator[_Decoded]) -> Iterator[_Decoded]:
    """The rows of ``parts`` in batches of `_BATCH` (the last one shorter, possibly empty), as
    the rosbags path makes them (the stamp-order stream sorts batch by batch)."""
    held, rows = [], 0
    for part in parts:
        held.append(part)
        rows += part.stamps_ns.size
        while rows >= _BATCH:
            joined = _Decoded(*(np.concatenate(col) for col in zip(*held, strict=True)))
            yield _Decoded(*(col[:_BATCH] for col in joined))
            held = [_Decoded(*(col[_BATCH:] for col in joined))]
            rows -= _BATCH
    if held:
        yield _Decoded(*(np.concatenate(col) for col in zip(*held, strict=True)))
    else:
        yield _Decoded(np.empty(0, np.int64), np.empty((0, _N_IMU_DOUBLES)),
                       np.empty(0, object))


_MCAP_RECORD = struct.Struct('<BQ')  # opcode, record length
# a message record's head: opcode, length, channel id, sequence, log time, publish time
_MCAP_MESSAGE_HEAD = struct.Struct('<BQHIQQ')


def _close_mcap_chunk(storage) -> None:
    """What rosbags' `McapWriter.close_chunk` writes, byte for byte (MCAP: the Chunk record
    0x06, one Message Index record 0x07 per channel, the Chunk Index entry kept for the
    summary), with each channel's (log time, offset) pairs packed by numpy at once."""
    chunk, out = storage.chunk, storage.bio
    raw = chunk.bio.getvalue()
    packed = storage.compressor(raw)
    name = storage.compression.encode()
    t0, t1 = chunk.message_start_time, chunk.message_end_time
    body = b''.join((struct.pack('<QQQII', t0, t1, len(raw), 0, len(name)), name,
                     struct.pack('<Q', len(packed)), packed))
    chunk_start = out.tell()
    out.write(struct.pack('<BQ', 0x06, len(body)))
    out.write(body)
    chunk_end = out.tell()
    entry = []
    for cid, msgs in chunk.msgs.items():
        entry.append(struct.pack('<HQ', cid, out.tell()))
        pairs = np.asarray(msgs, dtype='<u8').reshape(-1).tobytes()
        out.write(struct.pack('<BQHI', 0x07, 6 + len(pairs), cid, len(pairs)))
        out.write(pairs)
    index = BytesIO()
    index.write(b''.join((
        struct.pack('<QQQQI', t0, t1, chunk_start, chunk_end - chunk_start, 10 * len(entry)),
        *entry, struct.pack('<QI', out.tell() - chunk_end, len(name)), name,
        struct.pack('<QQ', len(packed), len(raw)))))
    storage.chunks.append(index)
    storage.chunk = type(chunk)(2**63 - 1, 0, BytesIO(), defaultdict(list))


def _has_mcap_writer_internals(writer, storage) -> bool:
    """Whether rosbags' writer still has the internals `BagWriter.write_serialized_many`
    appends through (checked per call, so another rosbags version falls back to its public
    `write` instead of failing mid-bag)."""
    chunk = getattr(storage, 'chunk', None)
    return (all(hasattr(storage, a) for a in ('channel_stats', 'close_chunk',
                                              'message_start_time', 'message_end_time'))
            and all(hasattr(chunk, a) for a in ('bio', 'msgs', 'message_start_time',
                                                'message_end_time'))
            and all(hasattr(writer, a) for a in ('counts', 'min_timestamp', 'max_timestamp')))


def _mcap_sources(reader: AnyReader, topic: str):
    """[(mcap storage, channel ids of ``topic``), ...] when the topic's messages can be read
    straight from indexed mcap chunks in the order ``reader.messages`` yields them; else None
    (the rosbags reader is used). That order: storage files one after the other, each in log
    time (rosbags merges its chunks by (log time, chunk offset), a chunk's messages sorted
    stably by log time, keeping only those within the chunk's indexed time range). Read
    directly here, the chunks must not overlap in time (file order is then that order)."""
    if not reader.is2 or len(reader.readers) != 1:
        return None
    storage = getattr(reader.readers[0], 'storage', None)
    storages = getattr(storage, 'storages', None)
    if storages is None or storage.metadata.compression_mode == 'message':
        return None
    out = []
    for st in storages:
        if not isinstance(st, McapReader) or not st.chunks:
            return None
        ids = {c.id for c in st.connections if c.topic == topic and c.msgtype == IMU_MSGTYPE}
        chunks = sorted((c for c in st.chunks if any(c.channel_count.get(i, 0) for i in ids)),
                        key=lambda c: c.chunk_start_offset)
        if any(a.message_end_time > b.message_start_time
               for a, b in zip(chunks[:-1], chunks[1:], strict=False)):
            return None  # overlapping chunks: rosbags merges them
        out.append((st, ids, chunks))
    return out


def _mcap_decoded(sources, bag: Path, ros1: bool, fallback) -> Iterator[_Decoded]:
    """The messages of `_mcap_sources`, decoded chunk by chunk, in that order."""
    for st, ids, chunks in sources:
        with open(st.path, 'rb') as bio:
            for chunk in chunks:
                groups = _chunk_messages(_read_chunk(bio, chunk, bag), ids, chunk, bag)
                if not groups:
                    continue
                times = np.concatenate([g[0] for g in groups])
                if (len({g[1].shape[1] for g in groups}) == 1
                        and bool((times[1:] >= times[:-1]).all())):
                    rows = groups[0][1] if len(groups) == 1 else np.concatenate(
                        [g[1] for g in groups])
                    yield _decode_fixed(rows, ros1, fallback)
                else:  # out of log-time order, or of several lengths: one by one
                    msgs = [row for g in groups for row in g[1]]
                    order = np.argsort(times, kind='stable')  # ties in record order
                    yield _decode_fixed([msgs[i].tobytes() for i in order.tolist()], ros1,
                                        fallback)


def _read_chunk(bio, chunk, bag: Path) -> bytes:
    """The decompressed records of an mcap chunk (its index entry ``chunk``)."""
    bio.seek(chunk.chunk_start_offset + 9 + 24)
    head = bio.read(4)
    bio.seek(chunk.chunk_start_offset + 9 + 40 + len(chunk.compression))
    data = bio.read(chunk.compressed_size)
    if len(head) != 4 or len(data) != chunk.compressed_size:
        raise BagError(f'cannot read bag {bag}: corrupt or truncated (chunk at offset '
                       f'{chunk.chunk_start_offset} cut short)')
    (crc,) = struct.unpack('<I', head)
    try:
        return mcap_decompress(data, chunk.compression, chunk.uncompressed_size, crc)
    except Exception as err:  # rosbags raises ReaderError and the codecs' own errors
        raise BagError(f'cannot read bag {bag}: corrupt or truncated '
                       f'({_describe(err)})') from None


def _chunk_messages(buf: bytes, ids, chunk, bag: Path) -> list:
    """[(log times (m,) uint64, messages (m, L) uint8), ...] of the channels ``ids`` in an
    mcap chunk's records ``buf``, in record order, within the chunk's indexed time range (as
    rosbags keeps them). Runs of message records of one length are read as one array."""
    arr = np.frombuffer(buf, np.uint8)
    size, pos, window = len(buf), 0, 64
    ids_arr = np.array(sorted(ids), dtype=np.uint16)
    lo, hi = chunk.message_start_time, chunk.message_end_time
    groups = []
    while pos < size:
        if pos + 9 > size:
            raise BagError(f'cannot read bag {bag}: corrupt or truncated (record cut short '
                           f'in the chunk at offset {chunk.chunk_start_offset})')
        op, length = _MCAP_RECORD.unpack_from(buf, pos)
        step = 9 + length
        if pos + step > size:
            raise BagError(f'cannot read bag {bag}: corrupt or truncated (record overruns '
                           f'the chunk at offset {chunk.chunk_start_offset})')
        if op != 0x05:
            pos += step
            continue
        if length < 22:
            raise BagError(f'cannot read bag {bag}: corrupt or truncated (message record of '
                           f'{length} bytes)')
        # the following records of this length: one block (checked, the window doubling)
        m = min((size - pos) // step, window)
        block = arr[pos:pos + m * step].reshape(m, step)
        good = (block[:, 0] == 0x05) & (block[:, 1:9].copy().view('<u8').ravel() == length)
        run = m if good.all() else int(np.argmin(good))
        window = 2 * window if run == m else 64
        block = block[:run]
        channel = block[:, 9:11].copy().view('<u2').ravel()
        log_time = block[:, 15:23].copy().view('<u8').ravel()
        keep = np.isin(channel, ids_arr) & (log_time >= lo) & (log_time <= hi)
        if keep.all():
            groups.append((log_time, block[:, 31:]))
        elif keep.any():
            groups.append((log_time[keep], block[keep, 31:]))
        pos += run * step
    return groups


def _bag_storage(reader: AnyReader) -> str:
    if not reader.is2:
        return 'ros1'
    directory = getattr(reader.readers[0], 'storage', None)
    storages = getattr(directory, 'storages', None) or [directory]
    return 'sqlite3' if type(storages[0]).__name__.lower().startswith('sqlite') else 'mcap'


def read_imu_bag(path: str | Path, topic: str | None = None) -> ImuRecording:
    """Read one ``sensor_msgs/msg/Imu`` topic into an :class:`ImuRecording`.

    Times are header stamps (s; exact ns in ``notes['stamp_ns']``), sorted; messages whose stamp
    does not exceed the previous one are dropped (``dropped_duplicates``), non-finite ones too
    (``notes['dropped_nonfinite']``). ``topic=None`` picks the only Imu topic. Values are as in
    the messages: rad/s and m/s^2 in ``notes['frame_id']``.
    """
    bag = _bag_path(path)
    reader = _open_reader(bag)
    try:
        topic, conns = _select_topic(reader, bag, topic)
        batches = list(_decoded_batches(reader, bag, topic, conns))
        storage = _bag_storage(reader)
    finally:
        reader.close()
    stamps_ns = np.concatenate([b.stamps_ns for b in batches])
    doubles = np.concatenate([b.doubles for b in batches])
    frame_ids = np.concatenate([b.frame_ids for b in batches])
    n_messages = stamps_ns.size
    finite = np.isfinite(doubles[:, 13:16]).all(axis=1)
    finite &= np.isfinite(doubles[:, 25:28]).all(axis=1)
    order = np.argsort(stamps_ns[finite], kind='stable')
    keep_idx = np.flatnonzero(finite)[order]
    stamps_sorted = stamps_ns[keep_idx]
    unique = np.ones(stamps_sorted.size, dtype=bool)
    unique[1:] = stamps_sorted[1:] > stamps_sorted[:-1]
    keep_idx = keep_idx[unique]
    if keep_idx.size < 2:
        raise BagError(f'topic {topic!r} in bag {bag} has fewer than 2 usable messages')
    stamps_kept = stamps_ns[keep_idx]
    first = doubles[keep_idx[0]]
    distinct_frames = sorted(set(frame_ids[keep_idx].tolist()))
    notes = {
        'topic': topic,
        'frame_id': str(frame_ids[keep_idx[0]]),
        'msgtype': IMU_MSGTYPE,
        'storage': storage,
        'messages_read': int(n_messages),
        'dropped_nonfinite': int(n_messages - finite.sum()),
        'stamp_ns': stamps_kept,
        'angular_velocity_covariance': first[16:25].reshape(3, 3).copy(),
        'linear_acceleration_covariance': first[28:37].reshape(3, 3).copy(),
        'orientation_provided': bool(first[4] != -1.0),
    }
    if len(distinct_frames) > 1:
        notes['frame_ids'] = distinct_frames
    try:
        return ImuRecording(
            t_s=_ns_to_s(stamps_kept),
            gyro_rad_s=doubles[keep_idx, 13:16],
            accel_m_s2=doubles[keep_idx, 25:28],
            name=bag.stem if bag.is_file() else bag.name,
            source=f'{bag}:{topic}',
            dropped_duplicates=int(finite.sum() - keep_idx.size),
            notes=notes,
        )
    except ValueError as err:  # e.g. stamps closer than float64 resolution
        raise BagError(f'topic {topic!r} in bag {bag}: {err}') from None


class ImuSample(NamedTuple):
    """One Imu message: header stamp (s), gyro (3,) rad/s, accel (3,) m/s^2, frame id."""

    t_s: float
    gyro_rad_s: np.ndarray
    accel_m_s2: np.ndarray
    frame_id: str


class ImuMessageStream:
    """Iterator over one Imu topic in header-stamp order, decoding in batches.

    Messages are reordered over at least ``reorder_window`` messages (bags are stored in
    receive order, which may differ slightly from stamp order; decoding works in batches of
    4096, and a batch is always sorted as a whole); a message whose stamp does not exceed
    the last one yielded is skipped and counted in ``dropped_duplicates``, a non-finite one in
    ``dropped_nonfinite``. With ``with_stamp_ns=True`` items are (t_s, gyro, accel, frame_id,
    stamp_ns) with the exact integer stamp. The bag and topic are checked on construction.

    ``recorded_order=True``: every message as recorded (bag time order, as the recorder received
    them: what a live node would have seen), nothing reordered or dropped: the input gate
    decides (the replay's mode).
    """

    def __init__(
        self,
        path: str | Path,
        topic: str | None = None,
        *,
        reorder_window: int = 256,
        with_stamp_ns: bool = False,
        recorded_order: bool = False,
    ) -> None:
        if reorder_window < 0:
            raise ValueError(f'reorder_window must be >= 0, got {reorder_window}')
        self.bag = _bag_path(path)
        reader = _open_reader(self.bag)
        try:
            self.topic, _ = _select_topic(reader, self.bag, topic)
        finally:
            reader.close()
        self.reorder_window = int(reorder_window)
        self.with_stamp_ns = bool(with_stamp_ns)
        self.recorded_order = bool(recorded_order)
        self.dropped_duplicates = 0
        self.dropped_nonfinite = 0
        self.n_yielded = 0
        self._iter = None

    def __iter__(self):
        return self

    def __next__(self):
        if self._iter is None:
            self._iter = self._generate()
        return next(self._iter)

    def close(self) -> None:
        """Stop early and release the bag."""
        if self._iter is not None:
            self._iter.close()

    def _release(self, stamps, doubles, frames, last_ns):
        """The sorted rows whose stamp increases past ``last_ns``, as arrays
        (stamps_ns, doubles, frame_ids); counts the dropped repeats."""
        if stamps.size == 0:
            return stamps, doubles, frames
        # sorted stamps: a row is new iff it exceeds both the last one yielded and its
        # predecessor (a repeat or an older stamp is never yielded)
        previous = np.empty_like(stamps)
        previous[0] = last_ns[0]
        previous[1:] = np.maximum(stamps[:-1], last_ns[0])
        keep = stamps > previous
        self.dropped_duplicates += int(stamps.size - keep.sum())
        last_ns[0] = max(last_ns[0], int(stamps[-1]))
        if not keep.all():
            stamps, doubles, frames = stamps[keep], doubles[keep], frames[keep]
        self.n_yielded += int(stamps.size)
        return stamps, doubles, frames

    def iter_blocks(self):
        """The same messages as iterating the stream, as blocks of arrays:
        (stamps_ns int64 (n,), t_s (n,), gyro (n,3) rad/s, accel (n,3) m/s^2, frame_ids (n,))."""
        for stamps, doubles, frames in self._blocks():
            if stamps.size:
                yield (stamps, _ns_to_s(stamps), doubles[:, 13:16], doubles[:, 25:28], frames)

    def _generate(self):
        for stamps, doubles, frames in self._blocks():
            for k in range(stamps.size):
                stamp = int(stamps[k])
                t_s = _ns_to_s_scalar(stamp)
                row = doubles[k]
                if self.with_stamp_ns:
                    yield t_s, row[13:16], row[25:28], frames[k], stamp
                else:
                    yield ImuSample(t_s, row[13:16], row[25:28], frames[k])

    def _blocks(self):
        reader = _open_reader(self.bag)
        try:
            _, conns = _select_topic(reader, self.bag, self.topic)
            if self.recorded_order:
                for batch in _decoded_batches(reader, self.bag, self.topic, conns):
                    self.n_yielded += int(batch.stamps_ns.size)
                    yield batch.stamps_ns, batch.doubles, batch.frame_ids
                return
            pending = _Decoded(np.empty(0, np.int64), np.empty((0, _N_IMU_DOUBLES)),
                               np.empty(0, object))
            last_ns = [-(2**63)]
            for batch in _decoded_batches(reader, self.bag, self.topic, conns):
                finite = np.isfinite(batch.doubles[:, 13:16]).all(axis=1)
                finite &= np.isfinite(batch.doubles[:, 25:28]).all(axis=1)
                self.dropped_nonfinite += int((~finite).sum())
                stamps = np.concatenate([pending.stamps_ns, batch.stamps_ns[finite]])
                doubles = np.concatenate([pending.doubles, batch.doubles[finite]])
                frames = np.concatenate([pending.frame_ids, batch.frame_ids[finite]])
                order = np.argsort(stamps, kind='stable')
                stamps, doubles, frames = stamps[order], doubles[order], frames[order]
                cut = max(0, stamps.size - self.reorder_window)
                yield self._release(stamps[:cut], doubles[:cut], frames[:cut], last_ns)
                pending = _Decoded(stamps[cut:], doubles[cut:], frames[cut:])
            yield self._release(pending.stamps_ns, pending.doubles, pending.frame_ids,
                                last_ns)
        finally:
            reader.close()


def iter_imu_messages(path: str | Path, topic: str | None = None, **kw) -> ImuMessageStream:
    """Stream (t_s, gyro(3,), accel(3,), frame_id) of one Imu topic in stamp order.

    See :class:`ImuMessageStream` (keywords ``reorder_window``, ``with_stamp_ns``); raises
    :class:`BagError` at once for a missing/corrupt bag or a missing/ambiguous topic.
    """
    return ImuMessageStream(path, topic, **kw)


def write_walk_bag(walk, bag_path, truth_csv_path=None, *, storage: str = "mcap",
                   topic: str = "/imu/data_raw", frame_id: str = "imu_link",
                   stamp_offset_s: float = 0.0):
    """Write a `zupt_ros.core.sim.SimulatedWalk` as a ROS 2 bag of sensor_msgs/msg/Imu.

    Optionally also a truth CSV.

    The truth CSV has t, position NED (m), velocity NED (m/s), attitude quaternion wxyz, stance.
    """
    write_imu_bag(bag_path, walk.t_s + stamp_offset_s, walk.gyro_rad_s, walk.accel_m_s2,
                  topic=topic, frame_id=frame_id, storage=storage)
    if truth_csv_path is not None:
        data = np.column_stack([walk.t_s + stamp_offset_s, walk.position_m, walk.velocity_mps,
                                walk.attitude_q_wxyz, walk.stance.astype(float)])
        header = "t,north_m,east_m,down_m,vn,ve,vd,qw,qx,qy,qz,stance"
        np.savetxt(truth_csv_path, data, delimiter=",", header=header, comments="",
                   fmt="%.9f")
