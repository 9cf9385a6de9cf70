"""NRV re-entry vehicle simulator. The package root is the flight physics and the flight
specification (floor 0: never imports rclpy, argparse or matplotlib); ``ros/`` holds the
simulator and recorder nodes and the bag player, ``tools/`` the commands (docs/ARCHITECTURE.md)."""
