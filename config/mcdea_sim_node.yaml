# Parameters of mcdea_sim_node and mcdea_sim_lifecycle_node (the defaults). Use with
#   mcdea_sim_node --ros-args --params-file config/mcdea_sim_node.yaml
# or, after colcon build, share/mcdea_ros/config/mcdea_sim_node.yaml.
# The wildcard matches the node under any name or namespace.
# (live): changes while the node runs (ros2 param set), checked as at start-up;
# the others are read-only (set at start-up).
/**:
  ros__parameters:
    scene: paper_case_a          # shipped scene name or path to a scene YAML
    set: [""]                    # (live) overrides, one KEY=VALUE an item, e.g. ["device.gap=1.3e-3"] (no compile); alias: "k=v;k=v"
    use_scene_drive: false       # false: both membranes held at 0 V until commanded
    sensor_rate: 1000.0          # Hz, published laser readings
    internal_rate: 0.0           # Hz, samples seen by recorders; 0: sensor_rate
    integrator: ""               # rk4 | dopri5 | dop853 | rosenbrock23 | taylor; empty: the scene's
    step: 0.0                    # s, fixed step; 0: the scene's
    max_step: 0.0                # s, adaptive methods; 0: the scene's, capped at 1/4 sensor period unless free_run
    clock_mode: realtime         # realtime | sim_time | free_run (use_sim_time:=true selects sim_time; with free_run it is refused)
    real_time_factor: 0.0        # free_run only; 0: as fast as possible
    command_timeout: 1.0         # (live) s without a command -> safe_voltage; 0: never
    safe_voltage: 0.0            # (live) V
    command_reliability: reliable  # reliable | best_effort (docs/ros.md: command QoS)
    command_depth: 10            # keep-last depth of the command subscriptions
    reading_reliability: reliable  # reliable | best_effort (docs/ros.md: reading QoS)
    reading_depth: 0             # keep-last depth of the readings; 0: the system default (REP 2003)
    v_min: 0.0                   # (live) V, lower commands are clamped
    v_max: 5000.0                # (live) V, higher commands are clamped
    reject_margin: 1000.0        # (live) V, commands further outside the limits are refused
    noise_std: -1.0              # (live) m; negative: the scene's sensor value
    resolution: -1.0             # (live) m; negative: the scene's sensor value
    seed: 0                      # sensor noise seed
    frame_prefix: ""             # frames are <prefix>laser_I, <prefix>laser_II
    diagnostics_period: 1.0      # (live) s (wall), at least 0.05
    status_period: 0.0           # (live) s (wall): log a status line this often; 0: off, else at least 0.5 (scripts/run.sh: 2)
    catchup_budget: 0.02         # (live) s of wall time a tick may spend catching up
    max_lag: 0.5                 # (live) s behind the clock before skipping ahead (a slip)
    free_run_chunk: 0.05         # s of simulated time per advance in free_run
    realtime_priority: 0         # SCHED_FIFO priority of the simulation loop (1-99), memory locked; 0: off
    step_ticks: 1                # (live) publish periods one ~/step call advances while paused
    record_path: ""              # record every internal sample and command to a bag (NAME.mcap or a directory); empty: off
    record_overwrite: false      # true: replace an existing recording at record_path
    rerun_path: ""               # live Rerun view saved to this .rrd; empty: off
    rerun_url: ""                # live Rerun view to a viewer (rerun+http://HOST:PORT/proxy, serve, serve:PORT); empty: off
