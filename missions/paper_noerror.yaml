# The paper's scenario (Section V), benchmark "No error exists": the jammers sit
# exactly at their estimates (every uncertainty radius Q_j = 0); everything else as paper.yaml.
version: 1
name: paper_noerror
origin: {lat: -35.363261, lon: 149.165230, alt_amsl: 584.0}
time: {horizon: 20.0, slot: 0.5}
limits:
  v_max: 60.0
  v_min: 0.0
  h_min: 100.0
  h_max: 200.0
  d_min: 10.0
  jammer_margin: 0.0
  turn_max_deg: 45.0
  climb_max_deg: 45.0
radio:
  p_mean: 0.2
  p_peak: 0.5
  noise_dbm_per_hz: -169.0
  bandwidth_hz: 1.0
  beta0_db: -30.0
uavs:
  - {name: uav1, start: [50, 100, 200], end: [450, -100, 200], link: {url: "udpout:127.0.0.1:14551", sysid: 1}}
  - {name: uav2, start: [50, -100, 200], end: [450, 100, 200], link: {url: "udpout:127.0.0.1:14552", sysid: 2}}
ground_terminals:
  - {name: gt1, position: [100, -200, 0]}
  - {name: gt2, position: [200, 50, 0]}
  - {name: gt3, position: [100, 200, 0]}
  - {name: gt4, position: [400, -200, 0]}
jammers:
  - {name: j1, position: [100, -50, 0], radius: 0, power: 0.4}
  - {name: j2, position: [400, 50, 0], radius: 0, power: 0.4}
initial:
  association: {uav1: [gt3, gt4], uav2: [gt1, gt2]}
solver: {tolerance: 1.0e-3, max_iterations: 30, sca_steps: 10}
vehicle:
  firmware: ardupilot
  type: plane
  cruise_speed: 22.0
  airspeed_min: 10.0
  airspeed_max: 30.0
  max_bank_deg: 45.0
  max_climb_rate: 5.0
  takeoff_alt: 60.0
  end: loiter
  home: [0, 0, 0]
