"""rosbag2 (ROS 2 Jazzy) MCAP bags: message definitions and type hashes, QoS metadata, writer,
check/salvage, reader (``nrv_bag.bagio``).

Floor 0 (a pure core): knows MCAP and rosbag2, nothing of the NRV; never imports rclpy or
any other package of this project.
"""
