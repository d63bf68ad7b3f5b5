"""Packaging of zupt_ros (ament_python layout, plain setuptools).

Runtime Python dependencies are declared here; the ROS 2 client libraries
(rclpy and the message packages) are deliberately *not*: inside a ROS
workspace they come from the system ROS install, and outside one from the
PyPI wheels listed in requirements.txt. Declaring them here would let pip
shadow a workspace user's system rclpy.
"""

import os
import xml.etree.ElementTree as ET
from glob import glob

from setuptools import Extension, find_packages, setup

PACKAGE_NAME = 'zupt_ros'
HERE = os.path.dirname(os.path.abspath(__file__))
SAMPLE_BAG_DIR = os.path.join('data', 'xio_short_walk')


def _version_from_manifest():
    """Return the <version> of package.xml, the single source of the version."""
    root = ET.parse(os.path.join(HERE, 'package.xml')).getroot()
    return root.findtext('version').strip()


def _glob(pattern):
    """Glob relative to this file (colcon and pip may run us from elsewhere)."""
    return sorted(p for p in glob(pattern, root_dir=HERE) if os.path.isfile(os.path.join(HERE, p)))


def _sample_bag_data_files():
    """data_files entries for the sample bag directory, keeping its subfolders.

    The directory is optional: when it is absent nothing is installed.
    """
    entries = []
    top = os.path.join(HERE, SAMPLE_BAG_DIR)
    for dirpath, dirnames, filenames in os.walk(top):
        dirnames.sort()
        rel_dir = os.path.relpath(dirpath, HERE)
        files = sorted(os.path.join(rel_dir, name) for name in filenames)
        if files:
            sub = os.path.relpath(dirpath, top)
            dest = os.path.join('share', PACKAGE_NAME, SAMPLE_BAG_DIR)
            if sub != os.curdir:
                dest = os.path.join(dest, sub)
            entries.append((dest, files))
    return entries


def _kernel_extension():
    """The compiled filter loop (`zupt_ros.core.kernel`): plain C99 and the CPython API, no
    numpy headers. ``optional``: without a compiler the package installs and runs on the Python
    reference loop. ``-ffp-contract=off`` keeps a*b+c as two roundings (no fused multiply-add),
    the arithmetic of the Python reference."""
    args = [] if os.name == 'nt' else ['-std=c99', '-O3', '-ffp-contract=off']
    return Extension('zupt_ros.core._kernel', sources=['zupt_ros/core/_kernel.c'],
                     extra_compile_args=args, optional=True)


CONSOLE_SCRIPTS = [
    'zupt_node = zupt_ros.ros.node:main',
    'zupt_monitor = zupt_ros.ros.monitor_node:main',
    'zupt_replay = zupt_ros.cli.replay_cli:main',
    'zupt_import = zupt_ros.cli.import_cli:main',
    'zupt_predict = zupt_ros.cli.predict_cli:main',
    'zupt_demo = zupt_ros.cli.demo:main',
]

setup(
    name=PACKAGE_NAME,
    version=_version_from_manifest(),
    packages=find_packages(where=HERE, exclude=['test', 'test.*']),
    ext_modules=[_kernel_extension()],
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE_NAME]),
        ('share/' + PACKAGE_NAME, ['package.xml']),
        ('share/' + PACKAGE_NAME + '/config', _glob('config/*.yaml')),
        ('share/' + PACKAGE_NAME + '/launch', _glob('launch/*.launch.py')),
        *_sample_bag_data_files(),
    ],
    python_requires='>=3.11',
    # Lower bounds are those of Ubuntu 24.04 (the Jazzy platform) so that a
    # workspace install can use the python3-* system packages.
    install_requires=[
        'numpy>=1.26',
        'scipy>=1.11',
        'pyyaml>=6.0',
        'rosbags>=0.11',
        'matplotlib>=3.6',
    ],
    extras_require={'test': ['pytest>=7', 'hypothesis>=6']},
    zip_safe=True,
    maintainer='zupt_ros maintainers',
    maintainer_email='zupt_ros@example.invalid',
    description='Foot-mounted pedestrian INS with ZUPT-aided EKF and analytic error bounds '
    '(ROS 2 Jazzy).',
    license='Apache-2.0',
    entry_points={'console_scripts': CONSOLE_SCRIPTS},
)
