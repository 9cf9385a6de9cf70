"""nrv_design's ROS floor: the design node (``ros2 run nrv_design design``)."""
