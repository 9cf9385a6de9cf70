"""nrv_timers' ROS floor: the timer node (``ros2 run nrv_timers timers``)."""
