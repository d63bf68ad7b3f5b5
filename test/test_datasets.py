"""Specification of zupt_ros.io.datasets: real foot-IMU files into SI ImuRecordings.

Every preset is loaded from the real recordings shipped in ``test/data`` (the first seconds
of each file, bytes unchanged, at the same relative paths as the full collection) and checked
against the facts documented in their PROVENANCE.md files (row and duplicate counts of the
excerpts, rates, |accel| at rest, gyro peaks); the generic reader is checked on small files
written to tmp_path; wrong unit declarations must fail loudly.
"""

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.io import savemat

from zupt_ros.core.units import DEG_TO_RAD, STANDARD_GRAVITY_M_S2
from zupt_ros.io import datasets
from zupt_ros.io.datasets import (
    DATASETS,
    ImuRecording,
    load_csv,
    load_gaitmap_mocap,
    load_koroglu_gcp,
    load_koroglu_running_gcp,
    load_mat,
    load_preset,
    load_umn_mocap,
)

G = STANDARD_GRAVITY_M_S2

# Mean |accel| over the initial rest (first 0.5 s, inside every excerpt), m/s^2, as documented
# in each PROVENANCE.md of the full collection.
DOCUMENTED_REST_NORM_M_S2 = {
    'xio_short_walk': 1.0005 * G,
    'xio_long_walk': 0.9930 * G,
    'openshoe_figure8': 9.7896,
    'gaitmap_walk_left': 9.852,
    'gaitmap_walk_right': 9.823,
    'gaitmap_stair_up_left': 9.78,
    'gaitmap_stair_up_right': 9.49,
    'gaitmap_stair_down_left': 9.78,
    'gaitmap_stair_down_right': 9.49,
    **{f'koroglu_{n}': 1.0020 * G for n in range(31, 37)},
    # koroglu-running PROVENANCE: 9.81-9.85 at rest (0.2 % either side of 9.83)
    **{f'koroglu_running_{n}': 9.83 for n in (30, 51, 53, 56, 60, 66)},
    'umn_left': 9.904,
    'umn_right': 9.796,
}
# The NilsPod right-foot accelerometer of the stair samples reads ~3 % low (documented quirk).
LOW_SCALE_KEYS = {'gaitmap_stair_up_right', 'gaitmap_stair_down_right'}


@pytest.fixture(scope='module')
def recordings(data_dir):
    """Every DATASETS entry loaded once with its preset, from the excerpts in test/data."""
    return {entry.key: entry.load(data_dir) for entry in DATASETS}


def _initial_rest_norm(rec):
    first = rec.t_s < rec.t_s[0] + 0.5
    return float(np.linalg.norm(rec.accel_m_s2[first], axis=1).mean())


@pytest.mark.parametrize('key', [e.key for e in DATASETS])
def test_every_preset_gives_si_arrays_with_plausible_magnitudes(recordings, key):
    """Each recording loads as (N,3) SI arrays on a strictly increasing clock; |accel|
    over the first 0.5 s (rest) is within 0.5 % of the documented value and within 3 % of
    9.81 m/s^2 (3.5 % for the documented low-scale sensor); gyro peaks are 5-25 rad/s (a
    walking foot; deg/s left unconverted would be ~600)."""
    rec = recordings[key]
    n = len(rec)
    assert rec.gyro_rad_s.shape == (n, 3) and rec.accel_m_s2.shape == (n, 3)
    assert rec.t_s.dtype == np.float64 and np.all(np.diff(rec.t_s) > 0)
    rest = _initial_rest_norm(rec)
    assert rest == pytest.approx(DOCUMENTED_REST_NORM_M_S2[key], rel=0.005)
    assert rest == pytest.approx(9.81, rel=0.035 if key in LOW_SCALE_KEYS else 0.03)
    peak = np.abs(rec.gyro_rad_s).max()
    assert 5.0 < peak < 25.0
    assert rec.notes['dropped_nonfinite'] == 0


def test_xio_walks_drop_their_documented_duplicate_rows(recordings):
    """The short_walk.csv excerpt has 7149 rows of which 93 repeat the previous time stamp, the
    long_walk.csv excerpt 5966 with 50; the device clock gives ~398.3 / 398.5 Hz; units deg/s
    and g convert."""
    short, long_ = recordings['xio_short_walk'], recordings['xio_long_walk']
    assert short.dropped_duplicates == 93 and len(short) == 7149 - 93
    assert long_.dropped_duplicates == 50 and len(long_) == 5966 - 50
    assert short.notes['dropped_time_reversals'] == 0
    assert short.rate_hz == pytest.approx(398.3, abs=0.1)
    assert long_.rate_hz == pytest.approx(398.5, abs=0.1)
    assert short.duration_s == pytest.approx(17.998, abs=0.001)
    # first data row: 0,-0.1428319,-0.7708032,-0.2320606,-0.4937814,0.2420433,0.8312204
    assert short.t_s[0] == 0.0
    np.testing.assert_allclose(
        short.gyro_rad_s[0], np.array([-0.1428319, -0.7708032, -0.2320606]) * DEG_TO_RAD,
        rtol=1e-15)
    np.testing.assert_allclose(
        short.accel_m_s2[0], np.array([-0.4937814, 0.2420433, 0.8312204]) * G, rtol=1e-15)


def test_openshoe_has_no_time_column_so_t_is_index_over_820_hz(recordings):
    """OpenShoeDataSet.txt (excerpt): 4510 headerless rows, t = i / 820 exactly, accel columns
    first."""
    rec = recordings['openshoe_figure8']
    assert len(rec) == 4510
    np.testing.assert_array_equal(rec.t_s, np.arange(4510) / 820.0)
    assert rec.rate_hz == pytest.approx(820.0, rel=1e-9)
    # first row: 0.19594386,-0.42454505,9.86250782,-0.00349064,-0.01745320,-0.02443448
    np.testing.assert_array_equal(rec.accel_m_s2[0], [0.19594386, -0.42454505, 9.86250782])
    np.testing.assert_array_equal(rec.gyro_rad_s[0], [-0.00349064, -0.01745320, -0.02443448])


def test_gaitmap_index_column_is_samples_in_the_walk_and_seconds_in_the_stairs(recordings):
    """imu_sample.csv counts samples (0, 1, 2...), the stair files count seconds (1/204.8);
    both give 204.8 Hz, and the excerpts' 1024 / 1229 / 1434 rows span (n - 1) / 204.8 s."""
    walk = recordings['gaitmap_walk_left']
    up = recordings['gaitmap_stair_up_left']
    down = recordings['gaitmap_stair_down_right']
    for rec, n_rows in ((walk, 1024), (up, 1229), (down, 1434)):
        assert rec.rate_hz == pytest.approx(204.8, rel=1e-9)
        assert len(rec) == n_rows
        assert rec.duration_s == pytest.approx((n_rows - 1) / 204.8, rel=1e-12)


def test_gaitmap_feet_are_different_columns_and_foot_is_required(data_dir):
    """Both feet share one file: left and right are different signals; omitting foot is an
    error rather than a silent choice."""
    path = data_dir / 'gaitmap' / 'imu_sample.csv'
    left = load_preset('gaitmap', path, foot='left')
    right = load_preset('gaitmap', path, foot='right')
    # first data row: left acc_x 0.8808..., right acc_x 0.3115...
    assert left.accel_m_s2[0, 0] == pytest.approx(0.8808107066241624, rel=1e-15)
    assert right.accel_m_s2[0, 0] == pytest.approx(0.3115525903932168, rel=1e-15)
    assert right.gyro_rad_s[0, 0] == pytest.approx(-0.3230373811130934 * DEG_TO_RAD, rel=1e-15)
    with pytest.raises(ValueError, match='both feet'):
        load_preset('gaitmap', path)


def test_koroglu_scaled_variant_reads_g_and_rad_s(recordings):
    """SensorConnectData_31.csv (excerpt): 1300 samples at ~200 Hz, accel in g, gyro in rad/s."""
    rec = recordings['koroglu_31']
    assert len(rec) == 1300 and rec.dropped_duplicates == 0
    assert rec.rate_hz == pytest.approx(200.0, abs=0.05)
    assert rec.notes['variant'] == 'scaled'
    # first row: 0,0.580411494,0.159624532,-0.801277399,0.003722398,-0.002670883,0.0052455
    np.testing.assert_allclose(rec.accel_m_s2[0], np.array([0.580411494, 0.159624532,
                                                            -0.801277399]) * G, rtol=1e-15)
    np.testing.assert_allclose(rec.gyro_rad_s[0], [0.003722398, -0.002670883, 0.0052455])


def test_koroglu_estimated_variant_reads_m_s2_and_drops_invalid_rows(data_dir, tmp_path):
    """The exp >= 41 layout (estCompensatedAccel m/s^2, estAngularRate rad/s, ':valid' flags)
    built from exp 31's real samples reads back the same SI values; flagged rows are dropped."""
    src = load_preset('koroglu', data_dir / 'koroglu-gcp' / 'own' / 'SensorConnectData_31.csv')
    n = 1000
    prefix = 'inertial-6253.76535:'
    cols = ['Time']
    for field in ('estCompensatedAccel', 'estAngularRate'):
        for axis in 'XYZ':
            cols += [prefix + field + axis, prefix + field + axis + ':valid']
    valid = np.ones(n)
    valid[[10, 11, 500]] = 0
    table = [src.t_s[:n]]
    for arr in (src.accel_m_s2[:n], src.gyro_rad_s[:n]):
        for j in range(3):
            table += [arr[:, j], valid]
    path = tmp_path / 'SensorConnectData_41.csv'
    np.savetxt(path, np.column_stack(table), delimiter=',', header=','.join(cols), comments='',
               fmt='%.17g')
    rec = load_preset('koroglu', path)
    assert rec.notes['variant'] == 'estimated'
    assert rec.notes['dropped_invalid_flag'] == 3 and len(rec) == n - 3
    keep = np.ones(n, dtype=bool)
    keep[[10, 11, 500]] = False
    np.testing.assert_array_equal(rec.accel_m_s2, src.accel_m_s2[:n][keep])
    np.testing.assert_array_equal(rec.gyro_rad_s, src.gyro_rad_s[:n][keep])


# --------------------------------------------------------------------------- generic reader


def _write(path, text):
    path.write_text(text)
    return path


def _walk_like(n=400, seed=0):
    """A synthetic 'walking foot': |a| ~ g at rest half the time, gyro up to ~6 rad/s."""
    rng = np.random.default_rng(seed)
    phase = np.arange(n) % 100 >= 50
    gyro = rng.normal(0.0, 0.01, (n, 3))
    gyro[phase] += rng.normal(0.0, 3.0, (phase.sum(), 3))
    accel = np.tile([0.0, 0.0, G], (n, 1)) + rng.normal(0.0, 0.02, (n, 3))
    accel[phase] += rng.normal(0.0, 8.0, (phase.sum(), 3))
    return gyro, accel


def test_load_csv_by_names_drops_duplicate_nonfinite_and_empty_rows(tmp_path):
    """Named columns in any order; a repeated time stamp, a step back in time, a NaN, an inf
    and an empty cell each drop one row and are counted separately."""
    gyro, accel = _walk_like()
    t_ms = np.arange(gyro.shape[0]) * 5.0
    rows = [[repr(float(v)) for v in (*accel[i] / G, t_ms[i], *gyro[i] / DEG_TO_RAD)]
            for i in range(len(t_ms))]
    rows.insert(10, list(rows[9]))  # exact duplicate row (stamp 45 ms again)
    rows[20][3] = '1.0'  # steps back in time
    rows[30][0] = 'nan'
    rows[40][5] = 'inf'
    rows[50][1] = ''  # empty cell
    lines = ['ax,ay,az,t_ms,gx,gy,gz'] + [','.join(r) for r in rows]
    path = _write(tmp_path / 'log.csv', '\n'.join(lines) + '\n')
    rec = load_csv(path, time_column='t_ms', time_units='ms', gyro_columns=['gx', 'gy', 'gz'],
                   accel_columns=['ax', 'ay', 'az'], gyro_units='deg/s', accel_units='g')
    assert rec.dropped_duplicates == 2
    assert rec.notes['dropped_time_reversals'] == 1
    assert rec.notes['dropped_nonfinite'] == 3
    assert len(rec) == 400 + 1 - 2 - 3
    assert rec.rate_hz == pytest.approx(200.0)
    assert rec.t_s[0] == 0.0 and rec.t_s[1] == pytest.approx(0.005)
    np.testing.assert_allclose(rec.gyro_rad_s[0], gyro[0], rtol=1e-14)
    np.testing.assert_allclose(rec.accel_m_s2[0], accel[0], rtol=1e-14)


def test_load_csv_without_time_column_needs_a_rate(tmp_path):
    """Headerless whitespace text, integer columns: t = i / rate; no rate is an error."""
    gyro, accel = _walk_like()
    path = tmp_path / 'raw.txt'
    np.savetxt(path, np.column_stack([gyro, accel]), fmt='%.17g', delimiter=' ')
    rec = load_csv(path, gyro_columns=[0, 1, 2], accel_columns=[3, 4, 5], gyro_units='rad/s',
                   accel_units='m/s2', rate_hz=100.0, delimiter=None)
    np.testing.assert_array_equal(rec.t_s, np.arange(400) / 100.0)
    np.testing.assert_array_equal(rec.gyro_rad_s, gyro)
    with pytest.raises(ValueError, match='rate_hz'):
        load_csv(path, gyro_columns=[0, 1, 2], accel_columns=[3, 4, 5], gyro_units='rad/s',
                 accel_units='m/s2', delimiter=None)


def test_unknown_column_and_out_of_range_index_are_named_in_the_error(data_dir):
    """A misspelt header name lists the real columns; an index past the end says how many."""
    path = data_dir / 'xio-gait-tracking' / 'short_walk.csv'
    kw = dict(gyro_units='deg/s', accel_units='g', time_column=0)
    with pytest.raises(ValueError, match=r"'Gyro X' not found .*'Gyroscope X \(deg/s\)'"):
        load_csv(path, gyro_columns=['Gyro X', 2, 3], accel_columns=[4, 5, 6], **kw)
    with pytest.raises(ValueError, match='out of range: short_walk.csv has 7 columns'):
        load_csv(path, gyro_columns=[1, 2, 3], accel_columns=[4, 5, 9], **kw)
    with pytest.raises(ValueError, match='exactly 3 columns'):
        load_csv(path, gyro_columns=[1, 2], accel_columns=[4, 5, 6], **kw)


def test_a_non_monotonic_time_column_is_rejected_not_cleaned(data_dir):
    """Using a gyro column as time would 'drop' most rows: that is an error, not a quirk."""
    path = data_dir / 'xio-gait-tracking' / 'short_walk.csv'
    with pytest.raises(ValueError, match='time stamps do not increase'):
        load_csv(path, time_column=1, gyro_columns=[1, 2, 3], accel_columns=[4, 5, 6],
                 gyro_units='deg/s', accel_units='g')


# --------------------------------------------------------------------------- wrong units


XIO_COLS = dict(time_column=0, gyro_columns=[1, 2, 3], accel_columns=[4, 5, 6])
OPENSHOE_COLS = dict(rate_hz=820.0, gyro_columns=[3, 4, 5], accel_columns=[0, 1, 2])


@pytest.mark.parametrize(
    ('file', 'cols', 'gyro_units', 'accel_units', 'message'),
    [
        ('xio-gait-tracking/short_walk.csv', XIO_COLS, 'deg/s', 'm/s2',
         "accel units 'm/s2' look wrong.*in g"),
        ('xio-gait-tracking/short_walk.csv', XIO_COLS, 'rad/s', 'g',
         "gyro units 'rad/s' look wrong.*in deg/s"),
        ('openshoe-820hz/OpenShoeDataSet.txt', OPENSHOE_COLS, 'rad/s', 'g',
         "accel units 'g' look wrong.*in m/s\\^2"),
        ('openshoe-820hz/OpenShoeDataSet.txt', OPENSHOE_COLS, 'deg/s', 'm/s2',
         "gyro units 'deg/s' look wrong.*in rad/s"),
    ],
)
def test_wrong_unit_declarations_are_caught_with_the_fix(data_dir, file, cols, gyro_units,
                                                          accel_units, message):
    """Declaring g for m/s^2 (and back), or rad/s for deg/s (and back), on real walks raises
    a ValueError naming the likely right unit."""
    with pytest.raises(ValueError, match=message):
        load_csv(data_dir / file, gyro_units=gyro_units, accel_units=accel_units, **cols)


def test_swapped_gyro_and_accel_columns_are_caught(data_dir):
    """Accel columns holding gyro data give |a| at rest ~0: implausible in any unit."""
    with pytest.raises(ValueError, match='expected about 9.8 m/s'):
        load_csv(data_dir / 'openshoe-820hz/OpenShoeDataSet.txt', rate_hz=820.0,
                 gyro_columns=[0, 1, 2], accel_columns=[3, 4, 5], gyro_units='rad/s',
                 accel_units='m/s2')


def test_units_check_can_be_disabled_and_unknown_units_are_rejected(data_dir):
    """check=False trusts the caller (values then scale by the declared factor); an unknown
    unit string is an error."""
    path = data_dir / 'xio-gait-tracking/short_walk.csv'
    rec = load_csv(path, gyro_units='rad/s', accel_units='g', check=False, **XIO_COLS)
    assert rec.gyro_rad_s[0, 0] == pytest.approx(-0.1428319)
    with pytest.raises(ValueError, match='gyro units must be one of'):
        load_csv(path, gyro_units='rpm', accel_units='g', **XIO_COLS)


# --------------------------------------------------------------------------- .mat and presets


def test_load_mat_reads_koroglu_llio_layout(data_dir, tmp_path):
    """A .mat with imu_data (N x 6: accel m/s^2 then gyro rad/s) and timestamps reads back
    exactly; without timestamps it needs a rate."""
    src = load_preset('koroglu', data_dir / 'koroglu-gcp/own/SensorConnectData_31.csv')
    path = tmp_path / 'walk_LLIO.mat'
    savemat(path, {'imu_data': np.column_stack([src.accel_m_s2, src.gyro_rad_s]),
                   'timestamps': src.t_s[None, :]})
    rec = load_mat(path)
    np.testing.assert_array_equal(rec.t_s, src.t_s)
    np.testing.assert_array_equal(rec.accel_m_s2, src.accel_m_s2)
    np.testing.assert_array_equal(rec.gyro_rad_s, src.gyro_rad_s)
    savemat(path, {'imu_data': np.column_stack([src.accel_m_s2, src.gyro_rad_s])})
    with pytest.raises(ValueError, match='no .timestamps.'):
        load_mat(path)
    assert load_mat(path, rate_hz=200.0).t_s[10] == pytest.approx(0.05)


def test_unknown_preset_and_missing_file_are_clear_errors(tmp_path):
    """Preset names are checked; a missing file is FileNotFoundError naming it."""
    with pytest.raises(ValueError, match='unknown preset .*presets are: gaitmap, koroglu'):
        load_preset('vicon', tmp_path / 'x.csv')
    with pytest.raises(FileNotFoundError, match='x.csv'):
        load_preset('xio', tmp_path / 'x.csv')
    with pytest.raises(ValueError, match="preset 'xio': .*'foot'"):
        load_preset('xio', tmp_path / 'x.csv', foot='left')


def test_imu_recording_validates_its_arrays():
    """The container refuses non-increasing time, wrong shapes and NaN; it derives the rate."""
    t = np.array([0.0, 0.01, 0.02, 0.03])
    ok = ImuRecording(t, np.zeros((4, 3)), np.ones((4, 3)))
    assert ok.rate_hz == pytest.approx(100.0) and ok.n_samples == 4
    with pytest.raises(ValueError, match='strictly increase'):
        ImuRecording(t[[0, 1, 1, 3]], np.zeros((4, 3)), np.zeros((4, 3)))
    with pytest.raises(ValueError, match=r'shape \(4, 3\)'):
        ImuRecording(t, np.zeros((4, 2)), np.zeros((4, 3)))
    bad = np.zeros((4, 3))
    bad[2, 1] = math.nan
    with pytest.raises(ValueError, match='non-finite'):
        ImuRecording(t, np.zeros((4, 3)), bad)


# --------------------------------------------------------------------------- ground truth


def test_koroglu_gcp_from_mat_has_floor_positions_and_imu_indices(data_dir, recordings):
    """Walk 31: 34 footprints (strides 0..33) starting at (0, 0), with the IMU sample index and
    time of each stride from the stride CSV; each index inside the excerpt (the first four)
    points at that time in the recording."""
    gcp = load_koroglu_gcp(data_dir / 'koroglu-gcp/own/SensorConnectData_31.mat')
    assert gcp.frame == 'gcp_mat' and gcp.exist_and_correct
    np.testing.assert_array_equal(gcp.stride_number, np.arange(34))
    np.testing.assert_array_equal(gcp.xy_m[0], [0.0, 0.0])
    np.testing.assert_allclose(gcp.xy_m[1], [0.652, 0.018])
    assert gcp.tile_edge_length_m == pytest.approx(0.597)
    assert gcp.imu_index[:3].tolist() == [427, 615, 895]
    rec = recordings['koroglu_31']
    inside = gcp.imu_index < len(rec)
    assert inside.sum() == 4
    np.testing.assert_allclose(rec.t_s[gcp.imu_index[inside]], gcp.t_s[inside], atol=1e-12)


def test_koroglu_stride_csv_is_a_mirrored_rotation_of_the_mat_positions(data_dir):
    """The stride CSV's x/y are GCP_meters rotated and mirrored (a 2x2 map with det = -1),
    which an evaluation must know before fitting a rigid transform."""
    for n in range(31, 37):
        mat = load_koroglu_gcp(data_dir / f'koroglu-gcp/own/SensorConnectData_{n}.mat')
        csv = load_koroglu_gcp(data_dir / 'koroglu-gcp/stride_gcp_csv/'
                               f'SensorConnectData_{n}_strideIndex_timestamp_gcpX_gcpY.csv')
        assert csv.frame == 'pyshoe_nav'
        np.testing.assert_array_equal(csv.imu_index, mat.imu_index)
        m, *_ = np.linalg.lstsq(mat.xy_m, csv.xy_m, rcond=None)
        np.testing.assert_allclose(mat.xy_m @ m, csv.xy_m, atol=1e-9)
        assert np.linalg.det(m) == pytest.approx(-1.0, abs=1e-9)


def test_gaitmap_mocap_heel_positions_are_in_metres(data_dir):
    """mocap_sample.csv (excerpt: 500 frames, mm, 100 Hz): the heel (FCC) columns of the first
    row read in m, t = index / 100 s, and within the first 5 s of walking each heel moves
    several metres (a walking pace of ~1 m/s, not 1000x that)."""
    path = data_dir / 'gaitmap/mocap_sample.csv'
    # first data row: L_FCC 33250.77734375,10563.830078125,45.80315017700195 and
    # R_FCC 33243.19140625,10666.857421875,44.71524429321289 (mm)
    first_mm = {'left': [33250.77734375, 10563.830078125, 45.80315017700195],
                'right': [33243.19140625, 10666.857421875, 44.71524429321289]}
    for foot in ('left', 'right'):
        mocap = load_gaitmap_mocap(path, foot)
        assert mocap.position_m.shape == (500, 3) and mocap.t_s[-1] == pytest.approx(4.99)
        np.testing.assert_allclose(mocap.position_m[0], np.array(first_mm[foot]) * 1e-3,
                                   rtol=1e-15)
        horizontal = np.linalg.norm(mocap.position_m[:, :2] - mocap.position_m[0, :2], axis=1)
        assert 2.0 < horizontal.max() < 8.0
    with pytest.raises(ValueError, match="'left' or 'right'"):
        load_gaitmap_mocap(path, 'L')


def test_registry_lists_existing_files_with_known_truth_kinds(data_dir):
    """Every DATASETS entry names a relative path that exists in test/data (so every entry has
    an excerpt), a known preset and ground-truth kind, and a truth file where the kind needs
    one."""
    assert len({e.key for e in DATASETS}) == len(DATASETS)
    kinds = {e.truth for e in DATASETS}
    assert kinds <= {'closed_loop', 'mocap', 'umn_mocap', 'gcp', 'gcp_wcf', 'none'}
    assert {'closed_loop', 'mocap', 'umn_mocap', 'gcp', 'gcp_wcf'} <= kinds
    for entry in DATASETS:
        assert not Path(entry.relpath).is_absolute()
        assert entry.path(data_dir).is_file(), entry.relpath
        assert entry.preset in datasets.PRESETS
        if entry.truth in ('closed_loop', 'none'):
            assert entry.truth_path(data_dir) is None
        else:
            assert entry.truth_path(data_dir).is_file()


def test_koroglu_running_foot_prints_are_at_their_imu_samples(data_dir, recordings):
    """Run 53 (excerpt: the first 2400 samples, 12 s, with the 14 foot-prints inside them):
    measured foot-prints (GCP_wcf, m) from (0, 0), at the 0-based IMU rows strideIndex
    (270, 442, ...), whose times equal the full stride CSV's timestamps; 200 Hz."""
    path = data_dir / 'koroglu-running/SensorConnectData_53_GDLBIO.mat'
    gcp = load_koroglu_running_gcp(path)
    assert gcp.frame == 'gcp_wcf' and gcp.xy_m.shape == (14, 2)
    np.testing.assert_array_equal(gcp.xy_m[0], [0.0, 0.0])
    np.testing.assert_allclose(gcp.xy_m[1], [0.98, 0.041])
    assert gcp.imu_index[:2].tolist() == [270, 442]
    rec = recordings['koroglu_running_53']
    assert len(rec) == 2400
    np.testing.assert_allclose(rec.t_s[gcp.imu_index], gcp.t_s, atol=1e-12)
    assert rec.rate_hz == pytest.approx(200.0, rel=1e-3)
    with pytest.raises(ValueError, match='GCP_wcf'):
        load_koroglu_running_gcp(data_dir / 'koroglu-gcp/own/SensorConnectData_31.mat')


def test_umn_feet_at_60_hz_with_a_reference_position_per_sample(data_dir, recordings):
    """imuMeas{Left,Right}.csv (excerpt: the first 1800 samples, 30 s, at 60 Hz);
    positionGt.csv one reference position per sample, m, feet 0.15-0.6 m apart, read from the
    file's north-east-down frame into east, north, up."""
    left, right = recordings['umn_left'], recordings['umn_right']
    assert len(left) == len(right) == 1800
    assert left.rate_hz == pytest.approx(60.0)
    assert not np.array_equal(left.gyro_rad_s, right.gyro_rad_s)
    gt = data_dir / 'umn-dual-foot-mocap/positionGt.csv'
    pl, pr = load_umn_mocap(gt, 'left'), load_umn_mocap(gt, 'right')
    np.testing.assert_allclose(pl.t_s, left.t_s, atol=1e-12)
    gap = np.linalg.norm(pl.position_m[:, :2] - pr.position_m[:, :2], axis=1)
    assert 0.15 < gap.min() and gap.max() < 0.6
    # The file is north-east-down; the reference is returned z up (east, north, up): the
    # foot's height rises during each swing, and the left foot stands to the left of the
    # right one (positive cross product with the direction of walking).
    height = pr.position_m[:, 2]
    assert height.max() - height[:60].mean() > 0.05 > height[:60].mean() - height.min()
    heading = pr.position_m[900, :2] - pr.position_m[0, :2]
    left_of = pl.position_m[0, :2] - pr.position_m[0, :2]
    cross = heading[0] * left_of[1] - heading[1] * left_of[0]
    assert cross > 0.1 * np.linalg.norm(heading)
    raw = np.loadtxt(gt, delimiter=',', skiprows=1, max_rows=5)
    np.testing.assert_array_equal(pr.position_m[:5], raw[:, [5, 4, 6]] * [1, 1, -1])
    with pytest.raises(ValueError, match="'left' or 'right'"):
        load_umn_mocap(gt, 'both')


# -- streaming reader, header rule, time-unit check ---------------------------------------------
def _stream_all(path, **kw):
    stream = datasets.CsvStream(path, **kw)
    blocks = list(stream)
    summary = stream.finish()
    t, g, a = (np.concatenate([b[i] for b in blocks]) for i in range(3))
    return t, g, a, summary, len(blocks)


XIO_COLUMNS = dict(time_column='Time (s)',
                   gyro_columns=[f'Gyroscope {a} (deg/s)' for a in 'XYZ'],
                   accel_columns=[f'Accelerometer {a} (g)' for a in 'XYZ'],
                   gyro_units='deg/s', accel_units='g')


def test_csv_stream_in_small_blocks_equals_load_csv(data_dir, tmp_path):
    """Blocks of 500 rows give exactly load_csv's samples and counts (duplicates across block
    boundaries, a step back, bad cells), on the x-io excerpt and on a damaged copy of it."""
    src = data_dir / 'xio-gait-tracking' / 'short_walk.csv'
    lines = src.read_text().splitlines()
    lines[500] = lines[499]  # a duplicate exactly at a block boundary
    lines[1200] = lines[1200].replace(',', ',x', 1)  # a bad cell
    cells = lines[2000].split(',')
    cells[0] = '1.0'  # a step back in time
    lines[2000] = ','.join(cells)
    damaged = _write(tmp_path / 'damaged.csv', '\n'.join(lines) + '\n')
    for path in (src, damaged):
        ref = load_csv(path, **XIO_COLUMNS)
        t, g, a, summary, n_blocks = _stream_all(path, block_rows=500, **XIO_COLUMNS)
        assert n_blocks > 10
        np.testing.assert_array_equal(t, ref.t_s)
        np.testing.assert_array_equal(g, ref.gyro_rad_s)
        np.testing.assert_array_equal(a, ref.accel_m_s2)
        assert len(summary) == len(ref) and summary.dropped_duplicates == ref.dropped_duplicates
        for key in ('dropped_nonfinite', 'dropped_time_reversals', 'rows_read', 'columns',
                    'time_source'):
            assert summary.notes[key] == ref.notes[key], key
        assert summary.duration_s == pytest.approx(ref.duration_s, abs=0)
        assert summary.rate_hz == pytest.approx(ref.rate_hz, rel=0.01)
        assert summary.notes['accel_norm_at_rest_m_s2'] == pytest.approx(
            ref.notes['accel_norm_at_rest_m_s2'], rel=0.01)


def test_csv_stream_unit_check_sees_the_whole_file(tmp_path):
    """The units check of the stream uses an evenly spaced subsample of the whole file: a
    recording that rests for its first 100,000 rows (more than a block) and then walks still
    has its deg/s-declared rad/s gyro caught."""
    gyro, accel = _walk_like()
    rest_rows, tiles = 100_000, 250
    data = np.column_stack([np.arange(rest_rows + tiles * len(gyro)) / 100.0,
                            np.vstack([np.zeros((rest_rows, 3)), np.tile(gyro, (tiles, 1))]),
                            np.vstack([np.tile([0.0, 0.0, G], (rest_rows, 1)),
                                       np.tile(accel, (tiles, 1))])])
    path = tmp_path / 'long.csv'
    np.savetxt(path, data, fmt='%.6g', delimiter=',')
    kw = dict(time_column=0, gyro_columns=[1, 2, 3], accel_columns=[4, 5, 6],
              accel_units='m/s2')
    with pytest.raises(ValueError, match="gyro units 'deg/s' look wrong"):
        _stream_all(path, gyro_units='deg/s', **kw)
    *_, summary, _ = _stream_all(path, gyro_units='rad/s', **kw)
    assert len(summary) == len(data)


@pytest.mark.parametrize('declared, true_unit', [
    ('s', 'ms'), ('s', 'us'), ('ms', 's'), ('us', 'ns'), ('ns', 'ms')])
def test_implausible_rate_names_the_likely_time_unit(tmp_path, declared, true_unit):
    """Stamps (200 Hz) in another unit than declared give a rate outside 10 Hz - 10 kHz:
    refused by load_csv and by the stream (on its first block), naming the likely unit."""
    gyro, accel = _walk_like()
    t = np.arange(len(gyro)) * 0.005 / datasets.TIME_UNITS[true_unit]
    path = tmp_path / 'log.csv'
    np.savetxt(path, np.column_stack([t, gyro, accel]), fmt='%.12g', delimiter=',')
    kw = dict(time_column=0, time_units=declared, gyro_columns=[1, 2, 3],
              accel_columns=[4, 5, 6], gyro_units='rad/s', accel_units='m/s2')
    words = datasets._TIME_UNIT_WORDS[true_unit]
    for load in (lambda: load_csv(path, **kw), lambda: _stream_all(path, **kw)):
        with pytest.raises(ValueError, match=f'stamps look like {words} .*--time-units '
                           f'{true_unit}'):
            load()
    assert len(load_csv(path, check=False, **kw)) == len(gyro)  # the check can be switched off
    assert len(load_csv(path, **{**kw, 'time_units': true_unit})) == len(gyro)


def test_a_bad_cell_in_the_first_data_row_is_a_bad_row_not_a_header(tmp_path):
    """Header detection: a row is a header only if none of its cells is a number (or it
    holds a requested column name), so one bad cell in the first data row drops that row
    (counted) instead of turning it into a header."""
    gyro, accel = _walk_like()
    rows = [','.join(repr(float(v)) for v in (i * 0.005, *gyro[i], *accel[i]))
            for i in range(len(gyro))]
    rows[0] = rows[0].replace(',', ',oops', 1)
    kw = dict(gyro_units='rad/s', accel_units='m/s2', time_column=0)
    headerless = _write(tmp_path / 'a.csv', '\n'.join(rows) + '\n')
    named = _write(tmp_path / 'b.csv', 't,gx,gy,gz,ax,ay,az\n' + '\n'.join(rows) + '\n')
    for path, cols in ((headerless, ([1, 2, 3], [4, 5, 6])),
                       (named, (['gx', 'gy', 'gz'], ['ax', 'ay', 'az']))):
        for rec in (load_csv(path, gyro_columns=cols[0], accel_columns=cols[1], **kw),
                    _stream_all(path, gyro_columns=cols[0], accel_columns=cols[1], **kw)[3]):
            assert rec.notes['dropped_nonfinite'] == 1
            assert len(rec) == len(gyro) - 1
    # A header row holding a number in a name cell is still a header when it names columns.
    odd = _write(tmp_path / 'c.csv', 't,1,gy,gz,ax,ay,az\n' + '\n'.join(rows[1:]) + '\n')
    rec = load_csv(odd, gyro_columns=['1', 'gy', 'gz'], accel_columns=['ax', 'ay', 'az'], **kw)
    assert len(rec) == len(gyro) - 1


def test_time_rules_are_the_input_gate_s_in_memory_and_streamed_alike(tmp_path):
    """load_csv and CsvStream (blocks of 300 rows) apply the input gate's time rules: a
    future stamp mid-file is dropped alone (the old rule, every row after it not exceeding it
    dropped, refused the file); a jump forward is kept and counted, with the 9 rows before the
    confirming one (held, then kept); a bogus first stamp in the future is dropped alone (the
    rows that confirm the real time line after it are kept), not the file."""
    gyro, accel = _walk_like(2000)
    t0 = np.arange(2000) * 0.005 + 1.0
    kw = dict(time_column=0, gyro_columns=[1, 2, 3], accel_columns=[4, 5, 6],
              gyro_units='rad/s', accel_units='m/s2')
    cases = {'future': (lambda t: t.__setitem__(1000, t[1000] + 1000.0), [1000], 1, 0, 0),
             'forward': (lambda t: t.__setitem__(slice(1000, None), t[1000:] + 50.0),
                         [], 0, 0, 1),
             'first_future': (lambda t: t.__setitem__(0, 1e6), [0], 1, 0, 1)}
    for name, (edit, dropped, outliers, start, jumps) in cases.items():
        t = t0.copy()
        edit(t)
        path = tmp_path / f'{name}.csv'
        np.savetxt(path, np.column_stack([t, gyro, accel]), fmt='%.12g', delimiter=',')
        keep = np.setdiff1d(np.arange(2000), np.array(dropped, dtype=int))
        rec = load_csv(path, **kw)
        np.testing.assert_allclose(rec.t_s, t[keep], rtol=1e-12)
        assert rec.notes['dropped_time_outliers'] == outliers
        assert rec.notes['dropped_time_jump_start'] == start
        assert rec.notes['time_jumps'] == jumps and rec.dropped_duplicates == 0
        ts, _, _, summary, blocks = _stream_all(path, block_rows=300, **kw)
        assert blocks > 1
        np.testing.assert_array_equal(ts, rec.t_s)
        for key in ('dropped_time_outliers', 'dropped_time_jump_start', 'time_jumps'):
            assert summary.notes[key] == rec.notes[key], (name, key)
