# hardware_bridge in front of a Quanser SRV02 + rotary flexible link driver. There is no standard
# ROS 2 driver for the SRV02: this assumes a small driver node of your own around Quanser's HIL
# API (e.g. a Q8-USB or QPID card) that publishes the raw readings as sensor_msgs/JointState,
# `servo` = encoder counts, `tip` = strain-gauge volts, the effort of `servo` = the voltage it
# wrote to the DAC over the last period, and applies std_msgs/Float64 volts to the amplifier. Load after the loop's file:
#   ros2 run egeso_smc_ros hardware_bridge --ros-args \
#     --params-file config/ros/slfm.yaml --params-file config/ros/hardware_quanser.yaml
# Check every sign and gain on your unit before closing the loop (see README, Hardware bridge).
/**:
  ros__parameters:
    timing: realtime
    rate_hz: 1000.0
/**/hardware_bridge:
  ros__parameters:
    driver_state_topic: srv02/joint_states
    command_topic: srv02/motor_voltage
    command_type: float64
    publish_joint_states: true    # calibrated servo/tip on joint_states for the rest of the stack
    theta_joint: servo
    alpha_joint: tip
    applied_voltage: driver_effort  # the observer needs the voltage held, not the one last sent
    actuation_delay_samples: 1    # a command goes out with the driver's next sample: a constant delay
    autostart: true               # false: wait for a lifecycle manager (configure, activate)
    theta_units: counts
    theta_counts_per_rev: 4096  # SRV02 load-shaft encoder in quadrature
    theta_offset: 0.0             # [counts] reading at theta = 0 (the card resets it at start)
    theta_sign: 1.0
    alpha_units: volts
    alpha_gain: 1.0               # K_GAGE [rad/V] from your flexgauge's calibration: REPLACE
    alpha_offset: 0.0             # [V] strain-gauge reading at rest
    alpha_sign: 1.0
    voltage_limit: 10.0           # [V] the DAC range
    slew_rate: 0.0
    command_timeout: 0.05
    measurement_timeout: 0.05
    max_theta_jump: 0.2
    max_alpha_jump: 0.2
    theta_min: -1.5
    theta_max: 1.5
    alpha_limit: 0.3
