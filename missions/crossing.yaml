# Two fixed wings whose straight lines cross at the same time (issue 11): both start
# at 120 m in an altitude band of [80, 150] m, climbs <= 8 deg, d_min 40 m.  Neither
# UAV alone can leave the other 50 m of height (70 m < h_min, 170 m > h_max), so the
# initial point moves both apart vertically (one up, one down) around the crossing.
version: 1
name: crossing
origin: {lat: -35.363261, lon: 149.165230, alt_amsl: 584.0}
time: {horizon: 120.0, slot: 2.0}
limits:
  v_max: 28.0
  v_min: 14.0
  h_min: 80.0
  h_max: 150.0
  d_min: 40.0
  jammer_margin: 20.0
  turn_max_deg: 20.0
  climb_max_deg: 8.0
radio:
  p_mean: 0.2
  p_peak: 0.5
  noise_dbm_per_hz: -169.0
  bandwidth_hz: 1.0
  beta0_db: -30.0
uavs:
  - {name: uav1, start: [-1000, -1000, 120], end: [1000, 1000, 120]}
  - {name: uav2, start: [-1000, 1000, 120], end: [1000, -1000, 120]}
ground_terminals:
  - {name: gt1, position: [-600, -300, 0]}
  - {name: gt2, position: [300, 700, 0]}
  - {name: gt3, position: [-500, 600, 0]}
  - {name: gt4, position: [600, -500, 0]}
jammers:
  - {name: j1, position: [0, 300, 0], radius: 60, power: 0.4}
solver: {tolerance: 1.0e-3, max_iterations: 30, sca_steps: 5}
