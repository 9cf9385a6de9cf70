"""nrv_sim's ROS floor: the simulator node (``ros2 run nrv_sim sim``), the recorder node
(``ros2 run nrv_sim recorder``) and the bag player (``nrv replay``). The only modules of nrv_sim
that import rclpy."""
