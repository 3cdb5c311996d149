# ROS parameters of the identification run of the SLFM (config/scenarios/slfm_identification.yaml):
#   python -m egeso_smc_ros.bringup --scenario slfm_identification --controller identification
# The plant simulator reads theta as the SRV02's encoder does (4096 counts a revolution) and adds
# white noise to the flexgauge's alpha; on the arm the hardware bridge takes its place.
/**:
  ros__parameters:
    scenario: slfm_identification
    controller: identification
    timing: lockstep            # lockstep (sim time, deterministic) | realtime
    rate_hz: 1000.0
/**/plant_simulator:
  ros__parameters:
    command_timeout: 0.05
    lockstep_timeout: 1.0
    plant_substeps: 1
    use_disturbance_topic: true
    wait_for_peers: true
    encoder_counts_per_rev: 4096
    alpha_noise_std: 0.0005     # [rad]; a stand-in for the strain gauge's noise
    noise_seed: 0
    # Your unit instead of the data sheet's (the controller keeps its data-sheet design), e.g.
    # plant_perturbation: "{constants: {Km: 0.0088205, Ks: 1.4913}}"
    plant_perturbation: ""
/**/observer:
  ros__parameters:
    innovation_limit: 1.0
/**/reference_generator:
  ros__parameters:
    setpoint_profile: ""        # e.g. "{type: chirp, amplitude: 0.2, start_frequency: 0.1, end_frequency: 10.0, duration: 30.0}"
    disturbance_profile: ""
