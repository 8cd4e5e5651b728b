# Seed paper 000, section 3 (A2), third experiment: the elevation is locked, the main rotor gets
# a constant input u_M0 (u_fixed; null = the hover input at each lock angle), the azimuth tracks
# random trapezoids; repeated at several elevation angles because the azimuth dynamics depend on
# the elevation.
name: azimuth
mode: azimuth
description: elevation locked at several angles, constant main input, azimuth tracks random trapezoids
duration_s: 120
ts: 0.05
seed: 3
u_fixed: null
lock_psi_deg: [-30, -15, 0, 15]
phi:
  kind: trapezoid
  low_deg: -90
  high_deg: 90
  hold_s: [8, 16]
  ramp_s: [2, 6]
# Input excitation (not in the seed's protocol; docs/identification.md "closed-loop data"): a PRBS
# added on the device to the data-collection controller's output, so that the input is not only
# the feedback of what the rig measured.
excitation:
  u_t: {kind: prbs, amplitude: 0.1, bit_s: 1.0}
