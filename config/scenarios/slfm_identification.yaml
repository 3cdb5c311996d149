# Identification experiment for the SLFM (Quanser SRV02 rotary flexible link): record a run that
# `python -m egeso_smc_ros.identify BAG` turns into your unit's eq. 42 (a32, a33, a42, b3).
# State x = [theta, alpha, theta_dot, alpha_dot] in rad and rad/s, u = motor voltage in V.
#
# Closed loop: the arm has an integrator (theta), so it is excited through a stabilising
# controller tracking the excitation; the controller stays the one command source and the
# bridge's safety layer applies unchanged. The controller is a GESOBC (eq. 2-3) designed in the
# core on the data sheet's model (preset slfm_quanser, eq. 40-41) with LOW gain: its poles move
# the integrator's pole from 0 to -5 (a 0.2 s time constant) and leave the others about where
# the plant has them (open loop: 0, -18.9, -11.1 +- 28.8j), so u carries the excitation (u = Kx
# x-hat + Kf d-hat + Kr r, Kx = [-2.89, 0.043, -0.229, -0.162]) rather than fighting it.
#
# Excitation: a PRBS set point (an m-sequence of 600 bits of 50 ms, +-0.2 rad): flat to within
# 3 dB up to ~9 Hz, which covers the zeros (3.3 Hz) and the flexible mode (4.6 Hz) of eq. 42.
# Checked in the core (test/test_core_identification.py) on the data sheet's plant and on plants with
# Ks, Km each +-20 %: |u| <= 2 V (inside the SRV02's +-10 V: never saturated), |alpha| <= 0.1 rad
# (the stated bound; the bridge's soft limit is 0.3 rad), |theta| <= 0.25 rad.
# Validation run: the same loop tracking a chirp (bringup --set "setpoint_profile={type: chirp, ...}";
# README, "Your SRV02").
name: slfm_identification
description: SLFM identification run, a low-gain GESOBC tracking a +-0.2 rad PRBS set point for 30 s
plant:
  preset: slfm_quanser                      # eq. 40-41 from the data sheet's constants
  saturation: {lower: -10.0, upper: 10.0}   # the SRV02 DAC range
initial_state: [0.0, 0.0, 0.0, 0.0]
setpoint: {type: prbs, amplitude: 0.2, bit_time: 0.05, length: 600, seed: 1}   # [rad], 30 s
disturbance: {type: constant, value: 0.0}
horizon: 30.0
step: 0.001
mode: sampled           # what the loop over ROS runs
controllers:
  identification:
    label: GESOBC (low gain, identification)
    type: gesobc
    state_feedback: {poles: [-5.0, -19.0, -11+29j, -11-29j]}
    observer: {k_d: 0, poles: [-20.0, -30.0, -40.0, -50.0, -60.0], initial_state: zero, measurement_hold: foh}
