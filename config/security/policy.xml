<?xml version="1.0" encoding="UTF-8"?>
<!--
  SROS2 access-control policy of egeso_smc_ros: one enclave per node, each granted exactly the
  topics and services that node uses (test/test_security_policy.py compares this file with the
  ROS graph of a running loop and bridge). Besides its own, every node gets what ROS itself needs
  and nothing more: /rosout, /parameter_events, /clock (sim time) and its parameter and type
  description services (~...). No wildcards.

  The profiles are for nodes at the root namespace (ns="/"); for an arm in a namespace set ns to
  it (e.g. ns="/arm1"): relative names resolve in it. The topic and service names are the
  defaults; a remap (or another driver_state_topic / command_topic of the bridge) needs the same
  change here. Only the controller may publish command: with security enforced, a stray
  publisher without its permissions cannot move the arm at all.

  Use (full ROS install, sros2):
    ros2 security create_keystore ~/egeso_keystore
    ros2 security create_enclave ~/egeso_keystore /egeso_smc_ros/controller   (one per enclave)
    ros2 security create_permission ~/egeso_keystore /egeso_smc_ros/controller config/security/policy.xml
    export ROS_SECURITY_KEYSTORE=~/egeso_keystore ROS_SECURITY_ENABLE=true ROS_SECURITY_STRATEGY=Enforce
    and start each node with its enclave: README, "Who may move the arm"

  The enclaves (no comments inside <enclaves>: sros2 0.13's generate_artifacts takes every child
  element of it, a comment included, for an enclave and fails with "failed to validate namespace"):
    plant_simulator: the simulated plant: samples out, the command in
    observer: the extended state observer
    controller: the controller: the one node that may publish command
    reference_generator: set point and disturbance profiles
    recorder: the bag: subscribes to what it records (its default topics)
    hardware_bridge: the real arm: the driver's state in, the safe voltage out (a managed node)
-->
<policy version="0.2.0">
  <enclaves>
    <enclave path="/egeso_smc_ros/plant_simulator">
      <profiles>
        <profile ns="/" node="plant_simulator">
          <topics publish="ALLOW">
            <topic>measurement</topic>
            <topic>joint_states</topic>
            <topic>ground_truth</topic>
            <topic>/clock</topic>
            <topic>/diagnostics</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>command</topic>
            <topic>disturbance</topic>
            <topic>/clock</topic>
            <topic>/parameter_events</topic>
          </topics>
          <services reply="ALLOW">
            <service>~describe_parameters</service>
            <service>~get_parameter_types</service>
            <service>~get_parameters</service>
            <service>~get_type_description</service>
            <service>~list_parameters</service>
            <service>~set_parameters</service>
            <service>~set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/egeso_smc_ros/observer">
      <profiles>
        <profile ns="/" node="observer">
          <topics publish="ALLOW">
            <topic>estimate</topic>
            <topic>/diagnostics</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>measurement</topic>
            <topic>/clock</topic>
            <topic>/parameter_events</topic>
          </topics>
          <services reply="ALLOW">
            <service>~describe_parameters</service>
            <service>~get_parameter_types</service>
            <service>~get_parameters</service>
            <service>~get_type_description</service>
            <service>~list_parameters</service>
            <service>~set_parameters</service>
            <service>~set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/egeso_smc_ros/controller">
      <profiles>
        <profile ns="/" node="controller">
          <topics publish="ALLOW">
            <topic>command</topic>
            <topic>controller_state</topic>
            <topic>/diagnostics</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>estimate</topic>
            <topic>setpoint</topic>
            <topic>/clock</topic>
            <topic>/parameter_events</topic>
          </topics>
          <services reply="ALLOW">
            <service>~describe_parameters</service>
            <service>~get_parameter_types</service>
            <service>~get_parameters</service>
            <service>~get_type_description</service>
            <service>~list_parameters</service>
            <service>~set_parameters</service>
            <service>~set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/egeso_smc_ros/reference_generator">
      <profiles>
        <profile ns="/" node="reference_generator">
          <topics publish="ALLOW">
            <topic>setpoint</topic>
            <topic>disturbance</topic>
            <topic>/diagnostics</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/clock</topic>
            <topic>/parameter_events</topic>
          </topics>
          <services reply="ALLOW">
            <service>~describe_parameters</service>
            <service>~get_parameter_types</service>
            <service>~get_parameters</service>
            <service>~get_type_description</service>
            <service>~list_parameters</service>
            <service>~set_parameters</service>
            <service>~set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/egeso_smc_ros/recorder">
      <profiles>
        <profile ns="/" node="recorder">
          <topics publish="ALLOW">
            <topic>/diagnostics</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>measurement</topic>
            <topic>estimate</topic>
            <topic>command</topic>
            <topic>controller_state</topic>
            <topic>setpoint</topic>
            <topic>disturbance</topic>
            <topic>ground_truth</topic>
            <topic>joint_states</topic>
            <topic>/clock</topic>
            <topic>/diagnostics</topic>
            <topic>/parameter_events</topic>
          </topics>
          <services reply="ALLOW">
            <service>~describe_parameters</service>
            <service>~get_parameter_types</service>
            <service>~get_parameters</service>
            <service>~get_type_description</service>
            <service>~list_parameters</service>
            <service>~set_parameters</service>
            <service>~set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/egeso_smc_ros/hardware_bridge">
      <profiles>
        <profile ns="/" node="hardware_bridge">
          <topics publish="ALLOW">
            <topic>measurement</topic>
            <topic>joint_states</topic>
            <topic>forward_command_controller/commands</topic>
            <topic>~transition_event</topic>
            <topic>/diagnostics</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>command</topic>
            <topic>driver/joint_states</topic>
            <topic>estop</topic>
            <topic>/clock</topic>
            <topic>/parameter_events</topic>
          </topics>
          <services reply="ALLOW">
            <service>reset_safety</service>
            <service>~change_state</service>
            <service>~get_available_states</service>
            <service>~get_available_transitions</service>
            <service>~get_state</service>
            <service>~get_transition_graph</service>
            <service>~describe_parameters</service>
            <service>~get_parameter_types</service>
            <service>~get_parameters</service>
            <service>~get_type_description</service>
            <service>~list_parameters</service>
            <service>~set_parameters</service>
            <service>~set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
  </enclaves>
</policy>
