"""launch_testing test of nrv_sim's nrv_flight.launch.py (run by tests/test_ros_flight.py
through the real `launch_test` command; the name keeps pytest from collecting it itself).

The launch file is included as a user would run it, recording to $NRV_LT_BAG and writing the
summary to $NRV_LT_SUMMARY, to the chute (stop:=chute, to keep it short): the flight reaches
its end while the test watches the simulator's output, and after the shutdown every process
exited 0.
"""
import os
import unittest

import launch
import launch_testing
import launch_testing.actions
import launch_testing.asserts
from ament_index_python.packages import get_package_share_directory
from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource


def generate_test_description():
    path = os.path.join(get_package_share_directory('nrv_sim'), 'launch', 'nrv_flight.launch.py')
    flight = IncludeLaunchDescription(
        PythonLaunchDescriptionSource(path),
        launch_arguments={'bag': os.environ['NRV_LT_BAG'], 'summary_out': os.environ['NRV_LT_SUMMARY'],
                          'stop': 'chute', 'rate_factor': '0'}.items())
    return launch.LaunchDescription([flight, launch_testing.actions.ReadyToTest()])


class TestFlightRuns(unittest.TestCase):

    def test_the_flight_ends(self, proc_output):
        proc_output.assertWaitFor('end: ', timeout=150, stream='stderr')


@launch_testing.post_shutdown_test()
class TestAfterShutdown(unittest.TestCase):

    def test_every_node_exited_cleanly(self, proc_info):
        launch_testing.asserts.assertExitCodes(proc_info)
