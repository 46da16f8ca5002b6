"""Every node of a road run on a full ROS 2 install: `ros2 launch piezo_bench road.launch.py`.

The source starts by itself once its inputs are matched (`autostart`); add a recorder with
`ros2 run piezo_bench recorder --ros-args -p bag_path:=DIR` (and add it to the source's
`sinks`). The `piezo-bench` command does all this, and more, without the launch system.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch_ros.actions import Node

from launch import LaunchDescription

NODES = ['quarter_car', 'transducer', 'harvester', 'daq', 'efficiency_monitor']


def generate_launch_description() -> LaunchDescription:
    config = os.path.join(get_package_share_directory('piezo_bench'), 'config', 'road.yaml')
    actions = [Node(package='piezo_bench', executable=name, name=name, parameters=[config]) for name in NODES]
    actions.append(
        Node(
            package='piezo_bench',
            executable='road_generator',
            name='road_generator',
            parameters=[config, {'autostart': True}],
        )
    )
    return LaunchDescription(actions)
