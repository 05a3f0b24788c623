"""The simulated MCDEA and its drive, with the shipped parameter files.

    ros2 launch mcdea_ros mcdea.launch.py
    ros2 launch mcdea_ros mcdea.launch.py drive_scene:=paper_case_d
    ros2 launch mcdea_ros mcdea.launch.py clock_mode:=free_run real_time_factor:=2.0
    ros2 launch mcdea_ros mcdea.launch.py namespace:=left drive:=false

Starts ``mcdea_sim_node`` (the device) with ``config/mcdea_sim_node.yaml``
and ``mcdea_drive_node`` (the paper's drive cases as waveform commands) with
``config/mcdea_drive_node.yaml``, both in ``namespace``. In free run the
device is the clock: it publishes ``/clock`` and the drive follows it
(``use_sim_time`` on the drive only; on the device it is refused).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.launch_description import LaunchDescription
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node

PACKAGE = "mcdea_ros"


def generate_launch_description():
    config = os.path.join(get_package_share_directory(PACKAGE), "config")
    namespace = LaunchConfiguration("namespace")
    clock_mode = LaunchConfiguration("clock_mode")
    free_run = PythonExpression(["'", clock_mode, "' == 'free_run'"])
    return LaunchDescription([
        DeclareLaunchArgument("namespace", default_value="",
                              description="namespace of both nodes (several devices side by side)"),
        DeclareLaunchArgument("scene", default_value="paper_case_a",
                              description="the device's scene (shipped name or path)"),
        DeclareLaunchArgument("drive_scene", default_value="paper_case_a",
                              description="whose drive the drive node publishes "
                                          "(paper_case_a/b/c/d)"),
        DeclareLaunchArgument("clock_mode", default_value="realtime",
                              description="realtime | free_run (the device publishes /clock)"),
        DeclareLaunchArgument("real_time_factor", default_value="0.0",
                              description="free_run: simulated s per wall s (0: as fast as possible)"),
        DeclareLaunchArgument("drive", default_value="true",
                              description="start the drive node too"),
        Node(
            package=PACKAGE,
            executable="mcdea_sim_node",
            name="mcdea_sim_node",
            namespace=namespace,
            output="screen",
            parameters=[
                os.path.join(config, "mcdea_sim_node.yaml"),
                {"scene": LaunchConfiguration("scene"),
                 "clock_mode": clock_mode,
                 "real_time_factor": LaunchConfiguration("real_time_factor")},
            ],
        ),
        Node(
            package=PACKAGE,
            executable="mcdea_drive_node",
            name="mcdea_drive_node",
            namespace=namespace,
            output="screen",
            condition=IfCondition(LaunchConfiguration("drive")),
            parameters=[
                os.path.join(config, "mcdea_drive_node.yaml"),
                {"scene": LaunchConfiguration("drive_scene"), "use_sim_time": free_run},
            ],
        ),
    ])
