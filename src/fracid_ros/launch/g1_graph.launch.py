"""
The fracid graph on the Wood-Berry plant G1 in lockstep, under one namespace (ROS 2 Jazzy install).

    ros2 launch fracid_ros g1_graph.launch.py namespace:=/g1 plant:=g1
    ros2 service call /g1/start_experiment std_srvs/srv/Trigger

trms_sim (lockstep, /clock) -> relay_pid (the shipped G1 loops) -> recorder (bags in
``bag_directory``) -> identifier -> tuner.  ``plant`` is g1 or g2 (the relay_pid settings of the
same name), or trms with ``relay_config:=trms``.  /clock is remapped into the namespace, so two
graphs can run in one domain.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch.substitutions import PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare


def generate_launch_description():
    namespace = LaunchConfiguration('namespace')
    plant = LaunchConfiguration('plant')
    relay_config = LaunchConfiguration('relay_config')
    clock = [('/clock', [namespace, '/clock'])]

    def config(package, name):
        return PathJoinSubstitution([FindPackageShare(package), 'config', name])

    sim_time = {'use_sim_time': True}
    return LaunchDescription([
        DeclareLaunchArgument('namespace', default_value='/g1'),
        DeclareLaunchArgument('plant', default_value='g1'),
        DeclareLaunchArgument('relay_config', default_value='g1.yaml'),
        DeclareLaunchArgument('bag_directory', default_value='bags'),
        Node(package='trms_sim', executable='trms_sim', namespace=namespace, remappings=clock,
             parameters=[{'plant': plant, 'mode': 'lockstep', 'lockstep_subscribers': 2,
                                     'lockstep_start_hold': 1.0}]),
        Node(package='relay_pid', executable='relay_pid', namespace=namespace, remappings=clock,
             parameters=[config('relay_pid', relay_config), sim_time]),
        Node(package='fracid_ros', executable='recorder', namespace=namespace, remappings=clock,
             parameters=[config('fracid_ros', 'recorder.yaml'), sim_time,
                         {'bag_directory': LaunchConfiguration('bag_directory')}]),
        Node(package='fracid_ros', executable='identifier', namespace=namespace, remappings=clock,
             parameters=[config('fracid_ros', 'identifier.yaml'), sim_time]),
        Node(package='fracid_ros', executable='tuner', namespace=namespace, remappings=clock,
             parameters=[config('fracid_ros', 'tuner.yaml'), sim_time]),
    ])
