# controller_node on a real vehicle (e.g. a BlueROV2 surge axis with T200 thrusters) instead of the SIL.
# Give it to controller_node only (its section is /**, so a later -p overrides it like any file value),
# AFTER the study's files; from the repository root (config/ = $(ros2 pkg prefix --share surge_sil)/config):
#   ros2 run surge_sil controller_node --ros-args \
#     --params-file config/plant.yaml --params-file config/controllers.yaml --params-file config/rov_dropin.yaml \
#     -r /surge/measured_speed:=/dvl/odom -r /surge/reference:=/surge/speed_setpoint \
#     -r /surge/thrust_cmd:=/thrusters/surge_force
# No scenario file is needed. Parameters and files apply in command-line order: append e.g.
# `-p controller:=mrc` to that line to start another preset.
# It starts UNCONFIGURED (a managed node; a lifecycle manager or you bring it up):
#   ros2 lifecycle set /controller_node configure && ros2 lifecycle set /controller_node activate
# and, active, DISARMED (0 N is published until armed):
#   ros2 service call /controller_node/enable std_srvs/srv/SetBool "{data: true}"
# and watch it with: ros2 topic echo /controller_node/status (from the start: 'unconfigured: not armed, ...',
# with the reason of a refused configure as last_error)
# plant.rate_hz (plant.yaml) is the controller's loop rate here: the law is discretised and stepped at it,
# holding the latest valid measurement between sensor samples.
/**:
  ros__parameters:
    controller: imc                 # a preset; law and gains.* only with controller: custom (else refused)
    autostart: false                # managed: ros2 lifecycle set /controller_node configure, then activate
    start_armed: false              # SIL default true (so `surge-sil run` works); a robot arms explicitly
    expected_subscribers: 0         # inputs open at once; the SIL default 1 (lockstep readiness) ignores
                                    # the DVL until something reads the command, and then reports it dead
    sync: latest                    # step every loop period with the latest valid reference/measurement
    measurement_type: odometry      # nav_msgs/Odometry twist.twist.linear.x (twist | odometry | float64)
    reference_type: twist           # geometry_msgs/TwistStamped linear.x (twist | float64)
    command_type: wrench            # geometry_msgs/WrenchStamped force.x [N] (wrench | float64)
    command_sign: 1.0               # -1.0 if the thruster driver's positive force points astern
    command_scale: 1.0              # newtons -> driver units
    input_reliability: best_effort  # also matches sensor-data (best-effort) publishers
    frame_id: base_link             # Odometry child_frame_id / TwistStamped frame_id; others are dropped
    u_min: -39.9                    # T200 at 16 V, reverse [N]
    u_max: 51.5                     # T200 at 16 V, forward [N]
    slew_rate: 400.0                # [N/s]
    deadband: 0.0                   # [N] at most u_max and |u_min| (else refused: that way would be 0 N)
    antiwindup: back_calculation    # Hanus conditioning on the IMC realisation (see core/safety.py)
    tracking_time_constant: 0.0     # 0 = full conditioning
    measurement_timeout: 0.5        # [s] a DVL at 5-10 Hz may miss a few pings; longer -> 0 N, latched
    measurement_min: -3.0           # [m/s] plausible surge speeds; anything else is dropped and counted
    measurement_max: 3.0
    reference_min: -2.0
    reference_max: 2.0
    status_rate: 2.0                # ~/status [Hz]
