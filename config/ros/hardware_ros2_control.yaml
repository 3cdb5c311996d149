# hardware_bridge in front of a ros2_control stack: joint_state_broadcaster publishes the joint
# states, a forward_command_controller takes the motor voltage. Load after the loop's file:
#   ros2 run egeso_smc_ros hardware_bridge --ros-args \
#     --params-file config/ros/slfm.yaml --params-file config/ros/hardware_ros2_control.yaml
# (observer, controller and reference_generator get the same two files.)
#
# The controller manager side (your robot's controllers.yaml), for reference:
#   controller_manager:
#     ros__parameters:
#       update_rate: 1000
#       joint_state_broadcaster: {type: joint_state_broadcaster/JointStateBroadcaster}
#       voltage_controller: {type: forward_command_controller/ForwardCommandController}
#   voltage_controller:
#     ros__parameters:
#       joints: [servo]
#       interface_name: voltage   # the hardware interface's command interface (or effort)
# The hardware interface exports a position state interface for `servo` (rad) and for `tip`
# (the strain gauge, here in volts), an effort state interface for `servo` that is the voltage it
# wrote to the amplifier over the last cycle [V] (applied_voltage: driver_effort below; if your
# `effort` is a current or a torque, set applied_voltage: forwarded, exact with actuation_delay_samples >= 1),
# and must hold 0 V on its own when commands stop: a
# forward_command_controller keeps the last command, and a bridge that dies cannot send 0 V.
/**:
  ros__parameters:
    timing: realtime              # hardware: every loop node in real time
    rate_hz: 1000.0
/**/hardware_bridge:
  ros__parameters:
    driver_state_topic: /joint_states                # joint_state_broadcaster
    command_topic: /voltage_controller/commands      # forward_command_controller/commands convention
    command_type: float64_multi_array
    publish_joint_states: false   # /joint_states is the broadcaster's; do not publish a second one
    theta_joint: servo
    alpha_joint: tip
    applied_voltage: driver_effort  # servo's effort = the voltage applied [V] (see above)
    actuation_delay_samples: 1    # a command goes out with the driver's next sample: a constant delay
    autostart: true               # false: wait for a lifecycle manager (configure, activate)
    theta_units: rad              # the hardware interface already converts counts
    theta_sign: 1.0
    theta_offset: 0.0
    alpha_units: volts
    alpha_gain: 1.0               # rad per V of your strain gauge: REPLACE with your calibration
    alpha_offset: 0.0             # [V] reading at zero deflection
    alpha_sign: 1.0
    voltage_limit: 10.0           # [V] DAC range
    slew_rate: 0.0                # [V/s] 0 = off
    command_timeout: 0.05         # [s]
    measurement_timeout: 0.05     # [s]
    max_theta_jump: 0.2           # [rad] between samples
    max_alpha_jump: 0.2
    theta_min: -1.5               # [rad] soft limits
    theta_max: 1.5
    alpha_limit: 0.3              # [rad]
