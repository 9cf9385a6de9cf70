"""NRV offline min-max design (the paper's 'Optimization Studies'): inner worst-case C_A
problems, outer timer/entry-angle design, Pontryagin verification, bang-bang extremals.
The package root is the design mathematics (floor 0: numpy/scipy, never rclpy, argparse or
matplotlib); ``ros/`` holds the design node, ``tools/`` the design-space plots, and
``optimize.py`` the command ``python -m nrv_design.optimize`` (docs/ARCHITECTURE.md)."""
