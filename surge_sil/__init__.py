"""surge_sil: ROS 2 Jazzy software-in-the-loop bench for thruster-driven surge-speed control."""

__all__ = ["__version__"]

__version__ = "0.1.0"
