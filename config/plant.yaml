# Plant: identified T200 thruster T(s) in series with the vehicle's surge integrator 1/(m s).
# ROS 2 parameter-file format, /** sections only (as in every file here): the installed copy is the nodes'
# default configuration; --params-file FILE and -p then override it in command-line order. The offline
# tools (surge-sil simulate/reproduce/tune) read the same files.
/**:
  ros__parameters:
    plant:
      mass: 2.0                                   # vehicle mass m [kg]
      # T(s) = num/den, highest power first. The paper's Eq. 1 prints 1351 for s^3; 135.1 is right (SPEC §2).
      thruster_num: [330.8, 16550.0, 5854.0]
      thruster_den: [1.0, 135.1, 18130.0, 550400.0, 134700.0]
      rate_hz: 200.0                              # fixed plant/loop rate; dt = 1/rate_hz
      # Beyond the paper (all off so the study's numbers stay reproducible):
      nonlinear:
        enabled: false                            # (m + X_udot) v' + D1 v + D2 v|v| = F behind T(s)
        added_mass: 0.0                           # X_udot [kg]
        linear_drag: 0.0                          # D1 [N s/m]
        quadratic_drag: 0.0                       # D2 [N s^2/m^2]
      actuator:
        saturation_enabled: false
        max_force: 51.5                           # T200 at 16 V, forward [N]
        min_force: -39.9                          # T200 at 16 V, reverse [N]
        deadband: 0.0                             # |command| below this gives no thrust [N]; 0 = off
        rate_limit: 0.0                           # max |d command/dt| [N/s]; 0 = off
