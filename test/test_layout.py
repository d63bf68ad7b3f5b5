"""Specification of the package layout: the folders are the architecture.

- ``zupt_ros.core`` is the ROS-free numerical core: it imports only the standard library, numpy,
  scipy and other ``zupt_ros.core`` modules (never ``zupt_ros.io``, ``ros``, ``cli``, rclpy,
  rosbags or any ROS message package);
- ``zupt_ros.io`` (bags, dataset readers, reports) may use rosbags but never rclpy, and never the
  ROS adapter or the command-line tools;
- ``zupt_ros.ros`` holds the rclpy adapter; ``zupt_ros.cli`` the console scripts;
- the public API of ``zupt_ros`` itself is the core's ``Navigator``/``NavConfig``.

Imports are read from the source with ``ast`` (including imports inside functions), so a lazy
import cannot hide a boundary violation.
"""

import ast
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / 'zupt_ros'
ROS_PACKAGES = {'rclpy', 'rcl_interfaces', 'sensor_msgs', 'geometry_msgs', 'nav_msgs',
                'std_msgs', 'std_srvs', 'diagnostic_msgs', 'builtin_interfaces', 'tf2_msgs',
                'rosidl_runtime_py'}
CORE_THIRD_PARTY = {'numpy', 'scipy', 'yaml'}


def _imports(path: Path):
    """Absolute module names imported anywhere in ``path`` (relative imports resolved)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = '.'.join(path.relative_to(PACKAGE.parent).with_suffix('').parts[:-1])
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split('.')
                base = base[:len(base) - node.level + 1]
                module = '.'.join(base + ([node.module] if node.module else []))
            else:
                module = node.module
            names.append(module)
            names += [f'{module}.{alias.name}' for alias in node.names]
    return names


def _modules(sub: str):
    return sorted((PACKAGE / sub).glob('*.py'))


@pytest.mark.parametrize('sub', ['core', 'io', 'ros', 'cli'])
def test_subpackages_exist_with_modules(sub):
    assert (PACKAGE / sub / '__init__.py').is_file()
    assert len(_modules(sub)) >= 2


def test_no_flat_modules_besides_the_package_init():
    assert [p.name for p in PACKAGE.glob('*.py')] == ['__init__.py']


@pytest.mark.parametrize('path', _modules('core'), ids=lambda p: p.name)
def test_core_imports_only_stdlib_numpy_scipy_and_core(path):
    for name in _imports(path):
        top = name.split('.')[0]
        if top == 'zupt_ros':
            assert name == 'zupt_ros.core' or name.startswith('zupt_ros.core.'), (path.name, name)
        else:
            assert top in sys.stdlib_module_names or top in CORE_THIRD_PARTY, (path.name, name)


@pytest.mark.parametrize('path', _modules('io'), ids=lambda p: p.name)
def test_io_uses_no_rclpy_and_no_adapter_or_cli(path):
    for name in _imports(path):
        top = name.split('.')[0]
        assert top not in ROS_PACKAGES, (path.name, name)
        assert not name.startswith(('zupt_ros.ros', 'zupt_ros.cli')), (path.name, name)


def test_core_is_importable_without_rosbags_or_rclpy(tmp_path):
    """A subprocess that blocks rclpy and rosbags can still import and run the core."""
    import subprocess

    code = (
        'import sys\n'
        'class Block:\n'
        '    def find_spec(self, name, path=None, target=None):\n'
        '        if name.split(".")[0] in ("rclpy", "rosbags", "sensor_msgs"):\n'
        '            raise ImportError("blocked: " + name)\n'
        'sys.meta_path.insert(0, Block())\n'
        'import numpy as np\n'
        'from zupt_ros import Navigator, NavConfig\n'
        'from zupt_ros.core import analytic, sim\n'
        'w = sim.simulate_walk(n_strides=3, rate_hz=100.0, seed=0)\n'
        'r = Navigator(NavConfig()).run(w.t_s, w.gyro_rad_s, w.accel_m_s2)\n'
        'assert np.isfinite(r.position).all()\n'
        'print("ok")\n'
    )
    env_path = str(PACKAGE.parent)
    import os

    env = dict(os.environ, PYTHONPATH=env_path + os.pathsep + os.environ.get('PYTHONPATH', ''))
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == 'ok'
