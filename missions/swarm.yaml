# A larger team ("swarm"): 6 fixed-wing UAVs cross a 2 km x 2 km field from west to
# east in 120 s (1 s slots), collecting data from 24 ground terminals laid out on a
# jittered 6 x 4 grid while 5 jammers of uncertain position interfere.
# Fixed-wing-ish limits: 12-30 m/s (C9/C2), turns <= 18 deg per 1-s slot (at 30 m/s a
# 95 m radius, 44 deg bank; at 20 m/s 64 m, 33 deg), climbs <= 10 deg, 30 m separation.
version: 1
name: swarm
origin: {lat: -35.363261, lon: 149.165230, alt_amsl: 584.0}
time: {horizon: 120.0, slot: 1.0}
limits:
  v_max: 30.0
  v_min: 12.0
  h_min: 100.0
  h_max: 200.0
  d_min: 30.0
  jammer_margin: 0.0
  turn_max_deg: 18.0
  climb_max_deg: 10.0
radio:
  p_mean: 0.2
  p_peak: 0.5
  noise_dbm_per_hz: -169.0
  bandwidth_hz: 1.0
  beta0_db: -30.0
uavs:
  - {name: uav1, start: [0, -750, 150], end: [2000, -750, 150]}
  - {name: uav2, start: [0, -450, 150], end: [2000, -450, 150]}
  - {name: uav3, start: [0, -150, 150], end: [2000, -150, 150]}
  - {name: uav4, start: [0, 150, 150], end: [2000, 150, 150]}
  - {name: uav5, start: [0, 450, 150], end: [2000, 450, 150]}
  - {name: uav6, start: [0, 750, 150], end: [2000, 750, 150]}
ground_terminals:
  - {name: gt1, position: [270, -836, 0]}
  - {name: gt2, position: [294, -344, 0]}
  - {name: gt3, position: [218, 360, 0]}
  - {name: gt4, position: [171, 951, 0]}
  - {name: gt5, position: [598, -905, 0]}
  - {name: gt6, position: [518, -335, 0]}
  - {name: gt7, position: [511, 291, 0]}
  - {name: gt8, position: [551, 909, 0]}
  - {name: gt9, position: [929, -853, 0]}
  - {name: gt10, position: [870, -222, 0]}
  - {name: gt11, position: [804, 246, 0]}
  - {name: gt12, position: [868, 827, 0]}
  - {name: gt13, position: [1076, -898, 0]}
  - {name: gt14, position: [1145, -233, 0]}
  - {name: gt15, position: [1171, 302, 0]}
  - {name: gt16, position: [1149, 860, 0]}
  - {name: gt17, position: [1372, -949, 0]}
  - {name: gt18, position: [1481, -348, 0]}
  - {name: gt19, position: [1429, 221, 0]}
  - {name: gt20, position: [1503, 845, 0]}
  - {name: gt21, position: [1713, -839, 0]}
  - {name: gt22, position: [1752, -244, 0]}
  - {name: gt23, position: [1772, 339, 0]}
  - {name: gt24, position: [1685, 907, 0]}
jammers:
  - {name: j1, position: [500, -300, 0], radius: 50, power: 0.4}
  - {name: j2, position: [1000, 500, 0], radius: 80, power: 0.4}
  - {name: j3, position: [1500, -600, 0], radius: 60, power: 0.4}
  - {name: j4, position: [700, 800, 0], radius: 40, power: 0.4}
  - {name: j5, position: [1400, 100, 0], radius: 100, power: 0.4}
solver: {tolerance: 1.0e-3, max_iterations: 30, sca_steps: 5}
vehicle:
  firmware: ardupilot
  type: plane
  cruise_speed: 20.0
  airspeed_min: 10.0
  airspeed_max: 30.0
  max_bank_deg: 45.0
  max_climb_rate: 5.0
  takeoff_alt: 60.0
  end: loiter
  home: [0, 0, 0]
