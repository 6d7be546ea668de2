# Metaheuristic PID tuning and the MRC-R* retune (`surge-sil tune`), paper §IV.
# ROS 2 parameter-file format; `tune --params-file FILE` (or `--weights FILE`, the same) merges a file of
# the same shape over this one key by key (e.g. only tuning.weights.du2); `tune --config-dir DIR` reads
# DIR/tuning.yaml in its place.
#
# J(θ) = Σ_s [ w_itae·ITAE_s + w_iae·IAE_s + w_u2·∫u_s² dt + w_du2·∫(du_s/dt)² dt
#              + ρ·max(0, OS_s − OS_ref)² ]   over θ = [Kp, Ki, Kd, Tf] within the bounds,
# every metric on the scenario's evaluation window exactly as `simulate` reports it (SPEC §5).
#
# The paper does not publish its weights. These make ITAE the primary term (ITAE ≈ 84 of J ≈ 142.5 at
# the tuned optimum, the rest IAE ≈ 7, ∫u² ≈ 14, ∫u̇² ≈ 35, overshoot ≈ 1.5) while energy and activity
# stay bounded: at the paper's gains ∫u² ≈ 2–3·10⁴ and ∫(du/dt)² ≈ 7–9·10⁸ under noise, so
# w_u2 = 1e-4 and w_du2 = 1e-8 make each worth a few units per scenario against ITAE ≈ 1–55, enough
# to stop the gains growing without bound; ρ = 1 per %² turns the OS_ref = 5 % soft limit into a
# steep wall (20 % overshoot costs 225 per scenario). J(pid_de) = 1111.5, J(pid_woa) = 155.7.
/**:
  ros__parameters:
    tuning:
      scenarios: [nominal, noise, wave, noise_wave]
      mode: continuous              # continuous (the paper's lsim) | sampled (Tustin PID, as the ROS graph)
      noise_seed: 0                 # sensor-noise record of the noisy scenarios: J is deterministic
      weights:
        itae: 1.0                   # w_T
        iae: 1.0                    # w_I
        u2: 1.0e-4                  # w_U  on ∫u² dt
        du2: 1.0e-8                 # w_D  on ∫(du/dt)² dt = Σ(Δu)²/dt
      overshoot_ref: 5.0            # OS_ref [%]
      overshoot_weight: 1.0         # ρ [1/%²]
      unstable_cost: 1.0e+9         # J of a candidate whose closed loop is unstable
      bounds:                       # θ = [kp, ki, kd, tf], the paper's search box
        lower: [0.0, 0.0, 0.0, 0.005]
        upper: [1000.0, 1000.0, 1000.0, 1000.0]
      budget: 3000                  # cost evaluations per tune (default for every method)
      seed: 1                       # optimiser seed: same seed, same result
      population: 30                # PSO swarm / WOA pod size; DE uses ceil(population / 4) × 4 members
      pso:                          # global-best PSO, Clerc–Kennedy constriction-equivalent coefficients
        inertia: 0.7298
        cognitive: 1.49618
        social: 1.49618
        max_velocity: 0.2           # velocity clamp, fraction of each bound's width
      de:                           # scipy.optimize.differential_evolution
        strategy: best1bin
        mutation: [0.5, 1.0]        # dithered F
        recombination: 0.7          # CR
      woa:                          # Mirjalili & Lewis 2016; a falls linearly from 2 to 0
        spiral: 1.0                 # b of the logarithmic spiral
      retune:                       # `tune --retune mrc`: min ∫u² on the wave case s.t. OS <= overshoot_max
        scenario: wave
        zeta: 0.9
        overshoot_max: 5.0          # [%]
        grid_wn: [2.75, 8.25, 10]   # paper's coarse grid: linspace(start, stop, count) [rad/s]
        grid_tau: [0.05, 0.15, 0.01]  # start, stop, step [s]
        fine_grid_wn: [2.75, 8.25, 111]   # 0.05 rad/s spacing
        fine_grid_tau: [0.05, 0.15, 0.005]
