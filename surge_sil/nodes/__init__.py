"""rclpy nodes of the bench: thin adapters putting the core objects (Plant, Wave, SensorNoise) on topics."""

from surge_sil._blas import single_threaded_blas

single_threaded_blas()  # before any node module imports numpy (a bare `ros2 run` starts here)
