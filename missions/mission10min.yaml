# A 10-minute mission at mission scale (issue 11): 8 fixed-wing UAVs cross a
# 10 km x 8 km area from west to east in 600 s (1-s slots, N = 600), each in its own
# lane 1 km apart, collecting data from 32 ground terminals (4 near each lane,
# jittered) while 6 jammers of uncertain position sit between the lanes.
# Fixed-wing limits: 14-28 m/s (C9/C2), turns <= 12 deg per 1-s slot (radius
# 67 m at 14 m/s, 134 m at 28 m/s), climbs <= 8 deg, 50 m separation.
# The straight lines (10 km in 600 s, 16.7 m/s) are a feasible start.
version: 1
name: mission10min
origin: {lat: -35.363261, lon: 149.165230, alt_amsl: 584.0}
time: {horizon: 600.0, slot: 1.0}
limits:
  v_max: 28.0
  v_min: 14.0
  h_min: 80.0
  h_max: 200.0
  d_min: 50.0
  jammer_margin: 20.0
  turn_max_deg: 12.0
  climb_max_deg: 8.0
radio:
  p_mean: 0.2
  p_peak: 0.5
  noise_dbm_per_hz: -169.0
  bandwidth_hz: 1.0
  beta0_db: -30.0
uavs:
  - {name: uav1, start: [-5000, -3500, 120], end: [5000, -3500, 120]}
  - {name: uav2, start: [-5000, -2500, 120], end: [5000, -2500, 120]}
  - {name: uav3, start: [-5000, -1500, 120], end: [5000, -1500, 120]}
  - {name: uav4, start: [-5000, -500, 120], end: [5000, -500, 120]}
  - {name: uav5, start: [-5000, 500, 120], end: [5000, 500, 120]}
  - {name: uav6, start: [-5000, 1500, 120], end: [5000, 1500, 120]}
  - {name: uav7, start: [-5000, 2500, 120], end: [5000, 2500, 120]}
  - {name: uav8, start: [-5000, 3500, 120], end: [5000, 3500, 120]}
ground_terminals:
  - {name: gt1, position: [-4047, -3775, 0]}
  - {name: gt2, position: [-1169, -3343, 0]}
  - {name: gt3, position: [968, -3882, 0]}
  - {name: gt4, position: [3406, -3318, 0]}
  - {name: gt5, position: [-3391, -2195, 0]}
  - {name: gt6, position: [-1355, -2778, 0]}
  - {name: gt7, position: [1380, -2281, 0]}
  - {name: gt8, position: [3460, -2847, 0]}
  - {name: gt9, position: [-3614, -1778, 0]}
  - {name: gt10, position: [-997, -1213, 0]}
  - {name: gt11, position: [1635, -1701, 0]}
  - {name: gt12, position: [3793, -1229, 0]}
  - {name: gt13, position: [-3867, -202, 0]}
  - {name: gt14, position: [-1462, -851, 0]}
  - {name: gt15, position: [1544, -318, 0]}
  - {name: gt16, position: [3724, -719, 0]}
  - {name: gt17, position: [-4084, 126, 0]}
  - {name: gt18, position: [-1306, 687, 0]}
  - {name: gt19, position: [1389, 299, 0]}
  - {name: gt20, position: [4071, 704, 0]}
  - {name: gt21, position: [-4124, 1700, 0]}
  - {name: gt22, position: [-1373, 1233, 0]}
  - {name: gt23, position: [1575, 1824, 0]}
  - {name: gt24, position: [3621, 1346, 0]}
  - {name: gt25, position: [-4022, 2101, 0]}
  - {name: gt26, position: [-1282, 2823, 0]}
  - {name: gt27, position: [894, 2341, 0]}
  - {name: gt28, position: [4027, 2797, 0]}
  - {name: gt29, position: [-3903, 3729, 0]}
  - {name: gt30, position: [-1579, 3307, 0]}
  - {name: gt31, position: [870, 3860, 0]}
  - {name: gt32, position: [3723, 3318, 0]}
jammers:
  - {name: j1, position: [-2500, -2000, 0], radius: 100, power: 0.4}
  - {name: j2, position: [2500, -2000, 0], radius: 80, power: 0.4}
  - {name: j3, position: [0, -1000, 0], radius: 120, power: 0.4}
  - {name: j4, position: [-2500, 1000, 0], radius: 80, power: 0.4}
  - {name: j5, position: [2500, 1000, 0], radius: 100, power: 0.4}
  - {name: j6, position: [0, 2000, 0], radius: 90, power: 0.4}
solver: {tolerance: 1.0e-3, max_iterations: 30, sca_steps: 5}
