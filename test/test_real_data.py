"""Real recordings (../shared/data): the default configuration, nothing tuned per file."""

import numpy as np

from zupt_ros import NavConfig, Navigator
from zupt_ros.io.datasets import load_preset


def test_xio_short_walk_closes_its_loop_within_ten_centimetres(shared_data):
    rec = load_preset("xio", shared_data / "xio-gait-tracking" / "short_walk.csv")
    res = Navigator(NavConfig()).run(rec.t_s, rec.gyro_rad_s, rec.accel_m_s2)
    p = res.position[res.aligned]
    path_m = np.sum(np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1))
    closure_m = float(np.linalg.norm(p[-1, :2] - p[0, :2]))
    assert 20.0 < path_m < 30.0  # the documented ~25 m loop
    assert closure_m < 0.10, closure_m  # x-io's own tracker: 82 mm (3-D)
    # the filter's own 3-sigma ellipse at the end contains the true end point (the start)
    e = p[-1, :2] - p[0, :2]
    cov = res.position_covariance[-1, :2, :2]
    assert float(e @ np.linalg.solve(cov, e)) < 11.8  # chi2(2) 99.73 %
