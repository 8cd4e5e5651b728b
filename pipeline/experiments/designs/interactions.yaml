# Seed paper 000, section 3 (A2), first experiment: both axes controlled by the data-collection
# controller, random trapezoids on both references, to capture the elevation/azimuth coupling.
name: interactions
mode: interactions
description: both axes controlled, random trapezoidal references on elevation and azimuth
duration_s: 600
ts: 0.05
seed: 1
psi:
  kind: trapezoid
  low_deg: -35
  high_deg: 30
  hold_s: [4, 12]
  ramp_s: [0.5, 3]
phi:
  kind: trapezoid
  low_deg: -100
  high_deg: 100
  hold_s: [8, 20]
  ramp_s: [2, 8]
# Input excitation (not in the seed's protocol; docs/identification.md "closed-loop data"): a PRBS
# added on the device to the data-collection controller's output, so that the input is not only
# the feedback of what the rig measured.
excitation:
  u_m: {kind: prbs, amplitude: 0.05, bit_s: 0.2}
  u_t: {kind: prbs, amplitude: 0.1, bit_s: 1.0}
