# The paper's Fig. 9: worst-case throughput against the mission time T, with
# no angle limits (alpha_max = 180, phi_max = 90), dt = 0.5 s (N = 2T), for the
# paper's five curves.  Every end point stays reachable: the longest
# start-to-end span is 447 m < v_max T = 600 m at T = 10 s.
#   mavplan sweep missions/fig9.yaml -o missions/figures
version: 1
name: fig9
base: paper.yaml
overrides:
  no_angle: true
grid:
  time.horizon: [10, 15, 20, 25, 30]
x: time.horizon
variants:
  "No error exists": {scheme: joint, radius_scale: 0}
  "Joint Q=(30,60)": {scheme: joint}
  "Joint Q=(30,90)": {scheme: joint, "jammers[j2].radius": 90}
  "No opt.": {scheme: no-opt}
  "Only Tra.": {scheme: only-traj}
plot:
  title: "Fig. 9: throughput against mission time (no angle limits)"
  xlabel: "mission time T (s)"
  ylabel: "worst-case sum throughput (bit/Hz)"
