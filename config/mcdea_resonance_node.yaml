# Parameters of mcdea_resonance_node (the defaults).
#   mcdea_resonance_node --ros-args --params-file config/mcdea_resonance_node.yaml
/**:
  ros__parameters:
    scene: paper_case_a        # its drive (DC, start frequency, AC amplitude) and sensor model
    set: [""]                  # scene overrides, KEY=VALUE an item (e.g. [drive.freq=60.0])
    mode: in_phase             # in_phase or anti_phase
    measure: I                 # laser read
    setpoint: 0.001            # m, amplitude to hold (half peak-to-peak)
    f_max: 0.0                 # Hz, highest drive frequency (a known fold); 0: none
    command_lead: 0.005        # s, a window's commands start this long after its last reading
    grid: 0.001                # s, the device's sample period
    start_time: 0.0            # s of simulation time; 0: at the first reading once active
    reliable_readings: false   # reliable laser subscription (a lockstep device)
