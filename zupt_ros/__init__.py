"""zupt_ros: foot-mounted pedestrian inertial navigation with zero-velocity updates.

Numerical core (numpy/scipy only): `units`, `so3`, `kalman`, `ekf`, `detectors`, `gait`,
`pipeline` (the `Navigator`), `sim`, `analytic`. Inside the core everything is SI and the
navigation frame is NED (x north, y east, z down), as in Wang et al. 2018; the body frame is the
sensor's own right-handed axes. ROS adapters (node, bag tools) convert to ENU (REP-103) once,
at the topic boundary.
"""

from zupt_ros.core.config import ConfigError, NavConfig
from zupt_ros.core.pipeline import Navigator, NavResult, NavState

__all__ = ["ConfigError", "NavConfig", "Navigator", "NavResult", "NavState"]
__version__ = "0.1.0"
