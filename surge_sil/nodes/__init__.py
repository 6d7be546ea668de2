"""rclpy nodes of the bench: thin adapters that put the core objects (Plant, Wave, SensorNoise, controllers) on topics."""
