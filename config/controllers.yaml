# Controller presets of the study (SPEC §4). Preset names are part of the interface.
# law: pid   -> kp + ki/s + kd s/(1 + tf s)
# law: mrc   -> C = M/(G(1-M)), M = wn^2/(s^2 + 2 zeta wn s + wn^2) * 1/(1 + tau_f s)
# law: imc   -> C = Q/((1-Q) G-), Q = 1/(lambda s + 1)^order
/**:
  ros__parameters:
    controller_names: [mrc, mrc_r, imc, pid_pso, pid_de, pid_woa]
    controllers:
      mrc:     {law: mrc, zeta: 0.9, wn: 5.5, tau_f: 0.10}
      mrc_r:   {law: mrc, zeta: 0.9, wn: 3.36, tau_f: 0.09}    # MRC-R*: unrounded fit 3.3645, 0.0902
      imc:     {law: imc, lambda: 0.20, order: 3}
      pid_pso: {law: pid, kp: 108.842, ki: 63.386, kd: 0.067, tf: 670.8282}
      pid_de:  {law: pid, kp: 108.909, ki: 63.386, kd: 0.000, tf: 571.4064}
      pid_woa: {law: pid, kp: 122.659, ki: 0.000, kd: 0.023, tf: 3.5256}
