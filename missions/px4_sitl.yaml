# A scenario PX4 SITL (SIH fixed wing, tuned airframe 10046) can fly: two fixed-wing
# UAVs, each crossing 2.0 km west to east in 160 s (2-s slots, N = 80) past 6 ground
# terminals and 2 jammers of uncertain position; j1 sits between the two rows of terminals.
# The airframe's airspeed band is FW_AIRSPD_MIN / TRIM / MAX = 10 / 15 / 20 m/s and its
# simulator has no wind, so ground speed = airspeed (groundspeed_ratio 1.0).  The plan's
# ground speeds stay in 11-19 m/s: 1 m/s of room on either side of the band, and a lead-in
# speed window wide enough for mavplan fly to find a common start from two holds.
# Turns <= 20 deg per 2-s slot: radius v dt / (20 deg) = 63 m at 11 m/s (bank 11 deg) to
# 109 m at 19 m/s (bank 19 deg); turns at slot corners need up to ~37 deg: max_bank_deg 40
# (PX4 FW_R_LIM 50).
# Climbs <= 8 deg: at most 2.5 m/s at 18 m/s (max_climb_rate 4 m/s; SIH climbs ~7 m/s).
# Homes are geodetic (each UAV its own, 400 m apart, 1.15 km west of the origin); the origin's
# height is 0 m AMSL because this airframe's home is at sea level (SIH_LOC_H0 0).
# Links: PX4 instance N (system id N+1) sends its API link to UDP 14540+N from boot; listening
# there (udpin) keeps one address across reconnects (PX4 answers only the first one that spoke).
version: 1
name: px4_sitl
origin: {lat: 47.397742, lon: 8.545594, alt_amsl: 0.0}
time: {horizon: 160.0, slot: 2.0}
limits:
  v_max: 19.0
  v_min: 11.0
  h_min: 80.0
  h_max: 140.0
  d_min: 50.0
  jammer_margin: 15.0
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
    start: [-1000, 600, 100]
    end: [1000, 600, 100]
    home: {lat: 47.399541, lon: 8.530337}
    link: {url: "udpin:127.0.0.1:14540", sysid: 1}
  - name: uav2
    start: [-1000, -600, 100]
    end: [1000, -600, 100]
    home: {lat: 47.395943, lon: 8.530337}
    link: {url: "udpin:127.0.0.1:14541", sysid: 2}
ground_terminals:
  - {name: gt1, position: [-580, 750, 0]}
  - {name: gt2, position: [0, 250, 0]}
  - {name: gt3, position: [580, 830, 0]}
  - {name: gt4, position: [-580, -830, 0]}
  - {name: gt5, position: [0, -250, 0]}
  - {name: gt6, position: [580, -750, 0]}
jammers:
  - {name: j1, position: [0, 0, 0], radius: 80, power: 0.4}
  - {name: j2, position: [-250, 900, 0], radius: 70, power: 0.4}
initial:
  association: {uav1: [gt1, gt2, gt3], uav2: [gt4, gt5, gt6]}
solver: {tolerance: 1.0e-3, max_iterations: 30, sca_steps: 5}
vehicle:
  firmware: px4
  type: plane
  cruise_speed: 15.0       # FW_AIRSPD_TRIM
  airspeed_min: 10.0       # FW_AIRSPD_MIN
  airspeed_max: 20.0       # FW_AIRSPD_MAX
  max_bank_deg: 40.0
  max_climb_rate: 4.0
  groundspeed_ratio: 1.0   # SIH: no wind, ground speed = airspeed
  takeoff_alt: 40.0
  end: land
  home: {lat: 47.397742, lon: 8.545594}
