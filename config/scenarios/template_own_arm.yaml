# A scenario for an arm of your own: copy this file, fill in your model, run it by path:
#   python -m egeso_smc_ros.reproduce ... / bringup --scenario my_arm.yaml --controller gesobc
# Every field is checked when the file is loaded; a wrong one is named in one line.
#
# The model here: one rigid joint driven by a motor, x = [q, q'] (rad, rad/s), u = motor
# voltage (V): J q'' = -b q' + K u + d, with J = 0.01 kg m^2, b = 0.05 N m s/rad,
# K = 0.1 N m/V, and d an unknown torque (the disturbance the observer estimates).
name: template_own_arm
description: One rigid joint with viscous friction (a template for your own arm)
plant:
  # x' = A x + Bu sat(u) + Bf d, y = C x (eq. 1). Replace with your matrices; y must be scalar.
  A: [[0.0, 1.0],
      [0.0, -5.0]]          # -b/J
  Bu: [[0.0], [10.0]]       # K/J
  Bf: [[0.0], [100.0]]      # 1/J: d enters as a torque on q''
  C: [[1.0, 0.0]]           # y = q
  state_names: [q, q_dot]
  saturation: {lower: -12.0, upper: 12.0}   # your amplifier's range [V]
initial_state: [0.0, 0.0]
# Profiles: constant, step, staircase, pulse, sine (see config/scenarios/*.yaml for each).
setpoint: {type: step, time: 0.5, final: 1.0}        # [rad]
disturbance: {type: step, time: 3.0, final: 0.05}    # d [N m] from 3 s
horizon: 6.0                # [s]
step: 0.001                 # sample period [s] (the loop's rate: 1 kHz)
mode: continuous            # reproduce's default integration; ROS runs are always sampled
transient_end: 3.0          # overshoot and settling are measured before the disturbance
controllers:
  gesobc:
    label: GESOBC
    type: gesobc
    # u = Kx x + Kf d-hat + Kr r (eq. 2-3), Kx placed from closed-loop poles (Ackermann).
    state_feedback: {poles: [-6.0, -8.0]}
    # Extended state observer (eq. 4); k_d = 0 estimates d, 1 also d'. Its poles 3-5 x faster
    # than the loop's; 'auto' k_d follows eq. 8 from the plant's zeros.
    observer: {k_d: 0, poles: [-25.0, -30.0, -35.0], initial_state: output}
  proposed:
    label: EGESO-SMC
    type: proposed
    surface: {c1: 6.0}          # sigma = c1 e + e' + d-hat-term (eq. 20)
    k_s: 8.0
    alpha: 4.0
    reaching_phase_elimination: true
    disturbance_derivative: observer_state
    observer: {k_d: 1, poles: [-25.0, -30.0, -35.0, -40.0], initial_state: output}
