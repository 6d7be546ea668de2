# Scenarios of the study (SPEC §3, §5). Each names which exogenous inputs are on and its
# evaluation window Tw. Shared wave/noise settings below; a scenario may override them.
/**:
  ros__parameters:
    scenario_names: [nominal, noise, wave, noise_wave]
    reference:
      step: 2.0                                   # r: step to 2 m/s at t = 0 from rest
    wave:
      model: regular                              # regular (A sin(2 pi f t + phi)) | jonswap (seeded irregular sea)
      amplitude: 8.0                              # A [N]
      frequency: 0.03                             # f [Hz]
      phase: 0.0                                  # phi [rad]
      jonswap_hs_force: 8.0                       # jonswap: significant force amplitude Hs/2-equivalent [N]
      jonswap_peak_frequency: 0.03                # jonswap: spectral peak [Hz]
      jonswap_gamma: 3.3                          # jonswap: peak enhancement factor
      jonswap_components: 64                      # jonswap: number of harmonic components
    noise:
      std: 0.12                                   # sigma of the speed-sensor noise [m/s]
    scenarios:
      nominal:
        wave_enabled: false
        noise_enabled: false
        duration: 50.0                            # simulated time [s]
        window: 8.0                               # evaluation window Tw [s]: every nominal row has MAE = IAE/8
      noise:
        wave_enabled: false
        noise_enabled: true
        duration: 50.0
        window: 50.0
      wave:
        wave_enabled: true
        noise_enabled: false
        duration: 50.0
        window: 50.0
      noise_wave:
        wave_enabled: true
        noise_enabled: true
        duration: 50.0
        window: 50.0
