# tuned by `gcpgp-opt tune`: study gcpgp-opt-tune, trial 55 (CLS-NR 0.9846) on 20 real dev egos, 20 synthetic-intersections seed 7
# use: gcpgp-opt benchmark --planners gcpgp-opt --planner-config gcpgp-opt=/tmp/d19/tune/run60/tuned.yaml
# The tuned config is NOT better than the shipped one on CLS-NR (a tie within the CI), on 40 validation scenarios the study never saw (95 % paired bootstrap CI).
cost:
  progress_reference_min_fraction: 0.8242801568934307
  weights:
    comfort: 0.11983563808291176
    consistency: 0.121883193614895
    mode_probability: 0.5423158260150482
    progress: 5.588479928126461
    route_deviation: 0.12845071352937543
    speed_limit: 2.207979020130083
    ttc: 9.160148253157002
gates:
  collision_margin_m: 0.18370269740074832
  margin_horizon_s: 1.6644328304434106
selector:
  hysteresis: 0.01822953184024482
speed_qp:
  time_gap_s: 0.7480138242714218
  w_a: 0.38223266488025964
  w_j: 0.6060916593222508
  w_v: 6.700438442750169
tail:
  previous_weight: 0.9219215387601281
  station_weight: 3.1650769330641335
