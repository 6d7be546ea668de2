"""rclpy nodes of the bench: thin adapters putting the core objects (Plant, Wave, SensorNoise) on topics."""
