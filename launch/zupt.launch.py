"""Launch zupt_node with the installed default parameters, listening on a raw IMU topic.

    ros2 launch zupt_ros zupt.launch.py
    ros2 launch zupt_ros zupt.launch.py params_file:=/path/to/my.yaml imu_topic:=/foot/imu

Arguments: ``params_file`` (default: share/zupt_ros/config/zupt.yaml), ``imu_topic`` (remapped
onto the node's ``imu`` input; default ``imu/data_raw``, the REP-145 raw IMU topic).
The node name is ``zupt_node``; the parameter file is keyed ``/**`` (any node name), see
two_feet.launch.py for renamed nodes.
"""

# ruff classifies `launch` as first-party (this directory is named launch/): keep ROS order.
import os  # noqa: I001

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

PACKAGE = 'zupt_ros'
EXECUTABLE = 'zupt_node'


def generate_launch_description():
    default_params = os.path.join(get_package_share_directory(PACKAGE), 'config', 'zupt.yaml')
    return LaunchDescription([
        DeclareLaunchArgument(
            'params_file', default_value=default_params,
            description='ROS 2 parameter file for zupt_node (see config/zupt.yaml)'),
        DeclareLaunchArgument(
            'imu_topic', default_value='imu/data_raw',
            description='sensor_msgs/Imu topic of the foot-mounted IMU'),
        Node(
            package=PACKAGE,
            executable=EXECUTABLE,
            name='zupt_node',
            parameters=[LaunchConfiguration('params_file')],
            remappings=[('imu', LaunchConfiguration('imu_topic'))],
            output='screen',
            emulate_tty=True,
        ),
    ])
