"""Launch two zupt_node instances, one per foot, with the installed default parameters.

    ros2 launch zupt_ros two_feet.launch.py
    ros2 launch zupt_ros two_feet.launch.py left_imu_topic:=/l/imu right_imu_topic:=/r/imu

Nodes ``left_foot`` and ``right_foot`` (outputs ``/left_foot/pose``, ``/right_foot/pose``, ...)
of executable ``zupt_node``. config/zupt.yaml is keyed ``/**``, so both renamed nodes get its
parameters. Each foot's estimate starts at its own origin, so each has its own world frame
(``node.world_frame``: ``left_foot_odom``, ``right_foot_odom``); the child frame follows each
IMU's header frame_id. Arguments: ``params_file`` (default share/zupt_ros/config/zupt.yaml),
``left_imu_topic`` / ``right_imu_topic`` (remapped onto each node's ``imu`` input).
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
            description='ROS 2 parameter file for both nodes (keyed /**, see config/zupt.yaml)'),
        DeclareLaunchArgument(
            'left_imu_topic', default_value='left_foot/imu/data_raw',
            description='sensor_msgs/Imu topic of the left foot IMU'),
        DeclareLaunchArgument(
            'right_imu_topic', default_value='right_foot/imu/data_raw',
            description='sensor_msgs/Imu topic of the right foot IMU'),
        Node(
            package=PACKAGE,
            executable=EXECUTABLE,
            name='left_foot',
            parameters=[LaunchConfiguration('params_file'),
                        {'node.world_frame': 'left_foot_odom'}],
            remappings=[('imu', LaunchConfiguration('left_imu_topic'))],
            output='screen',
            emulate_tty=True,
        ),
        Node(
            package=PACKAGE,
            executable=EXECUTABLE,
            name='right_foot',
            parameters=[LaunchConfiguration('params_file'),
                        {'node.world_frame': 'right_foot_odom'}],
            remappings=[('imu', LaunchConfiguration('right_imu_topic'))],
            output='screen',
            emulate_tty=True,
        ),
    ])
