# Two fixed wings whose straight lines cross at the same time (issue 11) in an altitude
# band of [110, 130] m, thinner than d_min = 40 m: no vertical move can separate them, so
# the initial point is restored to feasibility by a horizontal detour (each UAV bends
# sideways around the crossing), then Algorithm 1 starts from it.  Otherwise as
# missions/crossing.yaml: both at 120 m, climbs <= 8 deg, turns <= 20 deg per 2 s slot.
version: 1
name: crossing_flat
origin: {lat: -35.363261, lon: 149.165230, alt_amsl: 584.0}
time: {horizon: 120.0, slot: 2.0}
limits:
  v_max: 28.0
  v_min: 14.0
  h_min: 110.0
  h_max: 130.0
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
