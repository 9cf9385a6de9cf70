"""ros2 launch nrv_sim nrv_flight.launch.py [ca_before:=min ca_after:=max design:=FILE rate_factor:=1 record:=true live:=true]

The NRV closed loop on a full ROS 2 Jazzy install (launch/launch_ros are not on PyPI, so this file
is not run on the development machines; `nrv fly` does the same there). Starts the timer, design,
simulator (and recorder) nodes; the simulator reads its parameters from nrv_sim_params.yaml
(installed next to this file) and the launch arguments; when the simulator exits (touchdown) the
whole launch shuts down.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, RegisterEventHandler
from launch.conditions import IfCondition
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    share = get_package_share_directory('nrv_sim')
    params = os.path.join(share, 'launch', 'nrv_sim_params.yaml')
    arg = LaunchConfiguration
    args = [
        DeclareLaunchArgument('ca_before', default_value='nominal', description='C_A before separation: nominal|min|max'),
        DeclareLaunchArgument('ca_after', default_value='nominal', description='C_A after separation: nominal|min|max'),
        DeclareLaunchArgument('rate_factor', default_value='0.0', description='0 = as fast as possible, 1 = real time'),
        DeclareLaunchArgument('lockstep_dt_s', default_value='0.0', description='full lockstep frame (0 = event-driven)'),
        DeclareLaunchArgument('clock_tick_s', default_value='0.001', description='timer resolution [s]'),
        DeclareLaunchArgument('summary_out', default_value='', description='write the flight summary JSON here'),
        DeclareLaunchArgument('record', default_value='true', description='start the recorder'),
        DeclareLaunchArgument('bag', default_value='bags/nrv_launch', description='bag directory of the recorder'),
        DeclareLaunchArgument('live', default_value='false', description='serve the topics to Foxglove (live node)'),
        DeclareLaunchArgument('live_port', default_value='8765', description='port of the live server'),
        DeclareLaunchArgument('live_host', default_value='127.0.0.1', description='address of the live server (loopback)'),
    ]
    timers = Node(package='nrv_timers', executable='timers', name='timers', output='screen',
                  parameters=[{'clock_tick_s': arg('clock_tick_s')}])
    design = Node(package='nrv_design', executable='design', name='design', output='screen')
    recorder = Node(package='nrv_sim', executable='recorder', name='recorder', output='screen',
                    arguments=['--bag', arg('bag')], condition=IfCondition(arg('record')))
    live = Node(package='nrv_sim', executable='live', name='nrv_live', output='screen',
                arguments=['--port', arg('live_port'), '--host', arg('live_host')], condition=IfCondition(arg('live')))
    sim = Node(package='nrv_sim', executable='sim', name='sim', output='screen',
               parameters=[params, {'ca_before': arg('ca_before'), 'ca_after': arg('ca_after'),
                                    'rate_factor': arg('rate_factor'), 'lockstep_dt_s': arg('lockstep_dt_s'),
                                    'summary_out': arg('summary_out')}])
    end = RegisterEventHandler(OnProcessExit(target_action=sim, on_exit=[EmitEvent(event=Shutdown(reason='touchdown'))]))
    return LaunchDescription(args + [timers, design, recorder, live, sim, end])
