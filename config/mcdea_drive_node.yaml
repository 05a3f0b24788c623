# Parameters of mcdea_drive_node (the defaults: paper case a on membrane I).
#   mcdea_drive_node --ros-args --params-file config/mcdea_drive_node.yaml
/**:
  ros__parameters:
    scene: paper_case_a      # whose drive section is published (paper_case_b/c/d: the other cases)
    set: [""]                # scene overrides, one KEY=VALUE an item, e.g. ["drive.I.freq=40.0"]; alias: "k=v;k=v"
    overrides: [""]          # deprecated alias of set
    mode: waveforms          # waveforms: function generator settings, applied exactly; samples: a stream
    start_lead: 0.2          # s of simulation time: the drive starts this long after the node sees the device
    refresh_period: 0.25     # s: the current setting sent again (below the device's command_timeout)
    rate: 1000.0             # Hz, samples mode: command publish rate (on the ROS clock; use_sim_time works)
    duration: 0.0            # s; 0: forever
    end_voltage: 0.0         # V commanded after duration
    sweep_from: 0.0          # Hz
    sweep_to: 120.0          # Hz
    sweep_rate: 0.0          # Hz/s; > 0 turns every AC drive into a chirp
