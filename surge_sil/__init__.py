"""surge_sil: ROS 2 Jazzy software-in-the-loop bench for thruster-driven surge-speed control."""

__version__ = "0.1.0"
