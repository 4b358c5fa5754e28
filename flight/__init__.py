"""Flight-software algorithms: pure numpy/Pinocchio, no rclpy (nodes bind them to topics)."""
