# Seed paper 000, section 3 (A2), second experiment: the azimuth is locked, the tail rotor gets
# a constant input u_T0 (u_fixed), the elevation tracks random trapezoids.
name: elevation
mode: elevation
description: azimuth locked, constant tail input, elevation tracks random trapezoids
duration_s: 300
ts: 0.05
seed: 2
u_fixed: 0.03
psi:
  kind: trapezoid
  low_deg: -35
  high_deg: 30
  hold_s: [4, 12]
  ramp_s: [0.5, 3]
# Input excitation (not in the seed's protocol; docs/identification.md "closed-loop data"): a PRBS
# added on the device to the data-collection controller's output, so that the input is not only
# the feedback of what the rig measured.
excitation:
  u_m: {kind: prbs, amplitude: 0.05, bit_s: 0.2}
