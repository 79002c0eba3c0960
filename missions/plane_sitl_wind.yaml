# missions/plane_sitl.yaml planned to stay flyable in wind of up to 6 m/s from any
# direction (vehicle.wind_max): the optimizer's ground-speed band narrows from
# limits.v_min..v_max = 14..26 m/s to
#   max(14, 10 x 1.066 + 6) .. min(26, 30 x 1.066 - 6) = 16.66 .. 25.98 m/s,
# so ArduPlane's AIRSPEED_MIN 10 m/s still leaves a 6 m/s tailwind room to slow
# down to every planned ground speed (and AIRSPEED_MAX 30 m/s a 6 m/s headwind).
# Everything else is plane_sitl.yaml's (its comments below).
# A scenario ArduPlane SITL can fly (MAVLINK.md section 9): two fixed-wing UAVs
# around the SITL home (-35.363261, 149.165230, 584 m AMSL; the local origin), each
# crossing 2.4 km west to east in 160 s (2-s slots, N = 80) past 6 ground terminals
# and 2 jammers of uncertain position; j1 sits between the two rows of terminals.
# Ground speed 14-26 m/s: commanded airspeed = ground / 1.066 in this SITL build
# (13.1-24.4 m/s), inside ArduPlane's AIRSPEED_MIN..MAX = 10..30 m/s.
# Turns <= 20 deg per 2-s slot: radius v dt / (20 deg) = 80 m at 14 m/s (bank 14 deg)
# to 149 m at 26 m/s (bank 25 deg), well under the 45 deg roll limit.
# Climbs <= 8 deg: at most 3.6 m/s at 26 m/s (max_climb_rate 5 m/s).
# Separation 60 m: SITL tracks the plan to tens of metres, not metres.
# Links: instance 0 (sysid 1) on TCP 5760, instance 1 (-I 1, sysid 2) on TCP 5770.
version: 1
name: plane_sitl_wind
origin: {lat: -35.363261, lon: 149.165230, alt_amsl: 584.0}
time: {horizon: 160.0, slot: 2.0}
limits:
  v_max: 26.0
  v_min: 14.0
  h_min: 80.0
  h_max: 150.0
  d_min: 60.0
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
  - name: uav1
    start: [-1200, 600, 120]
    end: [1200, 600, 120]
    link: {url: "tcp:127.0.0.1:5760", sysid: 1}
  - name: uav2
    start: [-1200, -600, 120]
    end: [1200, -600, 120]
    link: {url: "tcp:127.0.0.1:5770", sysid: 2}
ground_terminals:
  - {name: gt1, position: [-700, 900, 0]}
  - {name: gt2, position: [0, 300, 0]}
  - {name: gt3, position: [700, 1000, 0]}
  - {name: gt4, position: [-700, -1000, 0]}
  - {name: gt5, position: [0, -300, 0]}
  - {name: gt6, position: [700, -900, 0]}
jammers:
  - {name: j1, position: [0, 0, 0], radius: 100, power: 0.4}
  - {name: j2, position: [-300, 1100, 0], radius: 80, power: 0.4}
initial:
  association: {uav1: [gt1, gt2, gt3], uav2: [gt4, gt5, gt6]}
solver: {tolerance: 1.0e-3, max_iterations: 30, sca_steps: 5}
vehicle:
  firmware: ardupilot
  type: plane
  cruise_speed: 20.0
  airspeed_min: 10.0
  airspeed_max: 30.0
  max_bank_deg: 45.0
  max_climb_rate: 5.0
  groundspeed_ratio: 1.066   # this ArduPlane SITL build flies 1.066 x the commanded airspeed (MAVLINK.md 9.1)
  wind_max: 6.0              # m/s: the band above
  takeoff_alt: 50.0
  end: loiter
  home: [0, 0, 0]
