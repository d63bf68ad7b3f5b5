"""Shared pytest set-up for zupt_ros.

- makes this checkout's ``zupt_ros`` importable (only if it is not already the one found);
- gives every test run a ROS domain of its own unless ROS_DOMAIN_ID is set (``make test``
  sets one per run), so parallel runs on one machine do not hear each other;
- ``repo_root`` and ``data_dir`` fixtures: ``data_dir`` is ``<repo>/test/data``, the real
  recordings shipped for the tests (see its README); nothing outside the repository is read.
"""

import importlib.util
import os
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
TEST_DATA_DIR = REPO_ROOT / 'test' / 'data'


def _checkout_package_is_importable():
    """True if ``import zupt_ros`` would load this checkout's package directory."""
    spec = importlib.util.find_spec('zupt_ros')
    if spec is None:
        return False
    locations = spec.submodule_search_locations or []
    return any(Path(p).resolve() == REPO_ROOT / 'zupt_ros' for p in locations)


if not _checkout_package_is_importable():
    sys.path.insert(0, str(REPO_ROOT))

# Must happen before any test calls rclpy.init(). Domain IDs 1..100 (0 is everyone's default).
os.environ.setdefault('ROS_DOMAIN_ID', str(os.getpid() % 100 + 1))


@pytest.fixture(scope='session')
def repo_root():
    """Path of the repository root (the directory holding package.xml)."""
    return REPO_ROOT


@pytest.fixture(scope='session')
def data_dir():
    """Path of the real recordings shipped for the tests, ``<repo>/test/data``."""
    return TEST_DATA_DIR


@pytest.fixture(scope='module')
def context():
    """One rclpy context per test module (ROS_DOMAIN_ID is per test run, see above)."""
    import rclpy
    import rclpy.context

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)
