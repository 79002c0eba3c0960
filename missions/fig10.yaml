# The paper's Fig. 10: worst-case throughput against the jammers' transmit
# power PJ (both jammers), T = 20 s, dt = 0.5 s, no angle limits, for the
# paper's five curves.
#   mavplan sweep missions/fig10.yaml -o missions/figures
version: 1
name: fig10
base: paper.yaml
overrides:
  no_angle: true
grid:
  "jammers[*].power": [0.1, 0.2, 0.4, 0.6, 0.8, 1.0]
variants:
  "No error exists": {scheme: joint, radius_scale: 0}
  "Joint Q=(30,60)": {scheme: joint}
  "Joint Q=(30,90)": {scheme: joint, "jammers[j2].radius": 90}
  "No opt.": {scheme: no-opt}
  "Only Tra.": {scheme: only-traj}
plot:
  title: "Fig. 10: throughput against jammer power (no angle limits)"
  xlabel: "jammer transmit power PJ (W)"
  ylabel: "worst-case sum throughput (bit/Hz)"
