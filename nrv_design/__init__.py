"""NRV offline min-max design (the paper's 'Optimization Studies'): inner worst-case C_A
problems, outer timer/entry-angle design, Pontryagin and direct-method verification.
Pure numpy/scipy; never imports rclpy (the ROS node is design_node.py)."""
