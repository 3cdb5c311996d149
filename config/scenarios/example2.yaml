# Example 2 of Bhaskarwar et al. 2022 (eq. 36-39, Table 2, Figures 5-7).
# Set-up that reproduces the paper's GESOBC and EGESOBC rows (see shared notes).
name: example2
description: Third-order unstable plant with a minimum-phase zero, d = tanh(x3) + w
plant:
  preset: example2
initial_state: [0.0, 0.0, 0.1]
setpoint: {type: constant, value: 0.0}
disturbance: {type: exp_transient, start: 5.0, amplitude: 5.0, time_constant: 2.0}
horizon: 20.0
step: 0.001
mode: continuous
transient_end: 5.0     # overshoot and settling time before the disturbance
controllers:
  gesobc:
    label: GESOBC
    type: gesobc
    state_feedback: {poles: [-5.0, -5.0, -5.0]}   # Kx = [-9, -18, -31.5]
    observer: {k_d: 0, poles: -5.0, initial_state: zero}
  egesobc:
    label: EGESOBC
    type: egesobc
    state_feedback: {poles: [-5.0, -5.0, -5.0]}
    observer: {k_d: auto, poles: -5.0, initial_state: zero}
    compensator: {remainder: exact}
    disturbance_derivative: observer_state
  lesosmc:
    label: LESOSMC
    type: lesosmc
    surface: {c1: 50.0}
    k_s: 20.0
    eta: 3.0
    switching: sign
    observer: {k_d: 0, poles: -5.0, initial_state: zero}
  proposed:
    label: Proposed
    type: proposed
    surface: {c1: 50.0}       # sigma = c1 y + y' (eq. 37): c = [0.5, 13.25, 37.5], c_d = 0.75
    k_s: 20.0
    alpha: 2.0
    reaching_phase_elimination: true
    disturbance_derivative: estimate_rate
    observer: {k_d: auto, poles: -5.0, initial_state: zero}
