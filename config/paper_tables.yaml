# Published performance indices of Bhaskarwar et al. 2022, for the comparison column of
# `python -m egeso_smc_ros.reproduce` only (never used in a computation).
# A value v printed under a header "(10^-k)" means v * 10^-k; `scale` holds those factors.
table1:
  scenario: example1
  title: "Table 1. Comparison of performance indices for Example 1"
  kind: simulation
  scale: {IAE: 1.0e-2, ISE: 1.0e-2, ITAE: 1.0, ITSE: 1.0e-2, control_ITAE: 1.0}
  rows:
    gesobc:   {IAE: 311.5, ISE: 256.1, ITAE: 13.47, ITSE: 1030, control_ITAE: 280.5}
    egesobc:  {IAE: 175.5, ISE: 103.9, ITAE: 5.827, ITSE: 254.4, control_ITAE: 284.4}
    lesosmc:  {IAE: 179.4, ISE: 101.8, ITAE: 6.910, ITSE: 322.3, control_ITAE: 355.5}
    proposed: {IAE: 96.66, ISE: 47.43, ITAE: 2.736, ITSE: 71.81, control_ITAE: 259.4}
table2:
  scenario: example2
  title: "Table 2. Comparison of performance indices for Example 2"
  kind: simulation
  scale: {IAE: 1.0e-3, ISE: 1.0e-3, ITAE: 1.0e-2, ITSE: 1.0e-3, control_ITAE: 1.0}
  rows:
    gesobc:   {IAE: 712.9, ISE: 67.52, ITAE: 569.8, ITSE: 456.7, control_ITAE: 246.5}
    egesobc:  {IAE: 233.3, ISE: 14.50, ITAE: 113.7, ITSE: 67.89, control_ITAE: 248.2}
    lesosmc:  {IAE: 113.3, ISE: 4.173, ITAE: 66.9, ITSE: 25.97, control_ITAE: 455.3}
    proposed: {IAE: 35.95, ISE: 0.3193, ITAE: 19.60, ITSE: 1.314, control_ITAE: 238.1}
slfm:
  scenario: slfm
  title: "Table 4 (experiment on the SRV02; our column is the simulation of Sec. 5.3.2)"
  kind: experiment
  scale: {IAE: 1.0e-2, ISE: 1.0e-3, ITAE: 1.0e-2, ITSE: 1.0e-3, control_ITAE: 1.0}
  rows:
    gesobc:   {IAE: 29.50, ISE: 88.51, ITAE: 54.59, ITSE: 37.66, control_ITAE: 1.885}
    egesobc:  {IAE: 28.69, ISE: 91.29, ITAE: 60.27, ITSE: 34.91, control_ITAE: 1.663}
    lesosmc:  {IAE: 34.22, ISE: 91.02, ITAE: 89.72, ITSE: 47.24, control_ITAE: 4.825}
    proposed: {IAE: 25.11, ISE: 78.97, ITAE: 42.06, ITSE: 23.29, control_ITAE: 1.650}
