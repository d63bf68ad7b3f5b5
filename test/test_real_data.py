"""Real recordings shipped in the repository: the default configuration, nothing tuned per file."""

import numpy as np

from zupt_ros import NavConfig, Navigator
from zupt_ros.io.bagio import read_imu_bag


def test_xio_short_walk_closes_its_loop_within_ten_centimetres(repo_root):
    """The whole x-io short walk (the demo bag data/xio_short_walk) navigated with NavConfig()
    walks ~25 m and ends within 10 cm of its start, inside the filter's 3-sigma ellipse."""
    rec = read_imu_bag(repo_root / "data" / "xio_short_walk" / "bag")
    stamp_ns = np.asarray(rec.notes["stamp_ns"], dtype=np.int64)
    t_s = (stamp_ns - stamp_ns[0]) * 1e-9  # device time from 0 s, exact to the ns
    res = Navigator(NavConfig()).run(t_s, rec.gyro_rad_s, rec.accel_m_s2)
    p = res.position[res.aligned]
    path_m = np.sum(np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1))
    closure_m = float(np.linalg.norm(p[-1, :2] - p[0, :2]))
    assert 20.0 < path_m < 30.0  # the documented ~25 m loop
    assert closure_m < 0.10, closure_m  # x-io's own tracker: 82 mm (3-D)
    # the filter's own 3-sigma ellipse at the end contains the true end point (the start)
    e = p[-1, :2] - p[0, :2]
    cov = res.position_covariance[-1, :2, :2]
    assert float(e @ np.linalg.solve(cov, e)) < 11.8  # chi2(2) 99.73 %
