# Example 1 of Bhaskarwar et al. 2022 (eq. 31-35, Table 1, Figures 2-4).
# The set-up that reproduces the paper's GESOBC and EGESOBC rows (see shared notes):
# omega = 3 from t = 6 s (Sec. 3.3; eq. 31 says 5 s), x(0) = [1, 0], 12 s, u in [-40, 30].
name: example1
description: Second-order non-minimum-phase-free nonlinear plant, mismatched d = exp(x1) + w
plant:
  preset: example1
  saturation: {lower: -40.0, upper: 30.0}
initial_state: [1.0, 0.0]
setpoint: {type: constant, value: 0.0}
disturbance: {type: step, time: 6.0, final: 3.0}
horizon: 12.0
step: 0.001
mode: continuous
transient_end: 6.0     # overshoot and settling time before the disturbance
controllers:
  gesobc:
    label: GESOBC
    type: gesobc
    state_feedback: {gain: [-4.0, -4.0]}   # A + Bu Kx poles at -2, -3
    observer: {k_d: 0, poles: -5.0, initial_state: zero}
  egesobc:
    label: EGESOBC
    type: egesobc
    state_feedback: {gain: [-4.0, -4.0]}
    observer: {k_d: auto, poles: -5.0, initial_state: zero}   # eq. 8 gives k_d = 1
    compensator: {remainder: exact}
    disturbance_derivative: observer_state
  lesosmc:
    label: LESOSMC
    type: lesosmc
    surface: {c1: 20.0}
    k_s: 5.0
    eta: 4.5
    switching: sign
    observer: {k_d: 0, poles: -5.0, initial_state: output}
  proposed:
    label: Proposed
    type: proposed
    surface: {c1: 20.0}       # sigma = c1 x1 + x2 + d-hat (eq. 20)
    k_s: 5.0
    alpha: 4.5
    reaching_phase_elimination: true
    # Eq. 34 writes d-hat' of the EGESO (k_d = 1), not the rate of x-hat3 (as eq. 39/44 do).
    disturbance_derivative: observer_state
    observer: {k_d: auto, poles: -5.0, initial_state: output}   # x-hat1(0) = y(0): sigma(0) = 20
