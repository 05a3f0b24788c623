# Parameters of mcdea_amplitude_controller (the defaults).
#   mcdea_amplitude_controller --ros-args --params-file config/mcdea_amplitude_controller.yaml
/**:
  ros__parameters:
    scene: paper_case_a        # its sensor model converts readings to displacement
    measure: I                 # laser whose magnet amplitude is held
    drive: I                   # membrane driven
    target_amplitude: 0.001    # m
    freq: 63.0                 # Hz
    dc: 1740.0                 # V
    ac_max: 1740.0             # V (also limited to dc)
    gain: 2.0e6                # V per (m s), integral gain
    window: 0.1                # s, amplitude estimation window
    rate: 1000.0               # Hz, command publish rate
