# ROS parameters of the closed loop for the 'example1' scenario, for all four nodes:
#   ros2 run egeso_smc_ros plant_simulator --ros-args --params-file config/ros/example1.yaml
# Plant, set-up and controller designs come from config/scenarios/example1.yaml (the one source of
# truth); this file only picks the scenario and controller and sets timing and node options.
# plant_simulator's `duration` (run length [s], 0 = until stopped, the default) is not set here,
# so that `-p duration:=14.0` or the launch argument of the same name takes effect.
/**:
  ros__parameters:
    scenario: example1
    controller: proposed          # gesobc | egesobc | lesosmc | proposed
    timing: lockstep            # lockstep (sim time, deterministic) | realtime
    rate_hz: 1000.0
/**/plant_simulator:
  ros__parameters:
    command_timeout: 0.05       # [s] real time: hold 0 V after this long without a command
    lockstep_timeout: 1.0       # [s] lockstep: warn and re-send a sample after this long
    plant_substeps: 1
    use_disturbance_topic: true
    wait_for_peers: true
/**/observer:
  ros__parameters:
    innovation_limit: 1.0
/**/reference_generator:
  ros__parameters:
    setpoint_profile: ""        # YAML mapping overrides the scenario's, e.g. "{type: step, time: 1.0, final: 0.5}"
    disturbance_profile: ""
