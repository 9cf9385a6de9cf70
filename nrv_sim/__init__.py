"""NRV re-entry vehicle simulator: numerical core (never imports rclpy)."""
