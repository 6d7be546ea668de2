"""A surge-speed PI controller in plain rclpy (no surge_sil import) for the bench's plant."""

from contextlib import suppress

import rclpy
from geometry_msgs.msg import TwistStamped, Vector3, Wrench, WrenchStamped
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

KP, KI = 108.9, 63.4  # [N/(m/s)], [N/m]: the study's PID-DE preset without its derivative term
DT, U_MIN, U_MAX = 0.005, -39.9, 51.5  # the bench's sample period [s] (200 Hz); T200 thrust limits [N]


class ExternalPi(Node):
    """u = KP e + KI ∫e dt with e = reference - measured speed [m/s]; u is the surge force [N]."""

    def __init__(self) -> None:
        super().__init__("external_pi")
        self.reference, self.integral = 0.0, 0.0
        self.command = self.create_publisher(WrenchStamped, "/surge/thrust_cmd", 10)  # reliable
        self.create_subscription(TwistStamped, "/surge/reference", self.on_reference, 10)
        self.create_subscription(TwistStamped, "/surge/measured_speed", self.on_measurement, 10)

    def on_reference(self, msg: TwistStamped) -> None:
        """Hold the latest reference."""
        self.reference = msg.twist.linear.x

    def on_measurement(self, msg: TwistStamped) -> None:
        """One PI step per measurement; the command echoes its stamp (in lockstep: the plant's sample)."""
        error = self.reference - msg.twist.linear.x
        u = min(max(KP * error + KI * self.integral, U_MIN), U_MAX)
        self.integral += error * DT if U_MIN < u < U_MAX else 0.0  # no windup while saturated
        self.command.publish(WrenchStamped(header=msg.header, wrench=Wrench(force=Vector3(x=u))))


if __name__ == "__main__":
    rclpy.init()
    with suppress(KeyboardInterrupt, ExternalShutdownException):
        rclpy.spin(ExternalPi())
