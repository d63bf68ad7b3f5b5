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


def _version() -> str:
    """The installed distribution's version; in a source tree without an install, the
    ``<version>`` of package.xml beside the package (package.xml is the single source)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("zupt_ros")
    except PackageNotFoundError:
        from pathlib import Path
        from xml.etree import ElementTree

        manifest = Path(__file__).resolve().parents[1] / "package.xml"
        try:
            return ElementTree.parse(manifest).getroot().findtext("version", "unknown")
        except (OSError, ElementTree.ParseError):
            return "unknown"


__version__ = _version()
