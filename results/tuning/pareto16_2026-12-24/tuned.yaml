# tuned by `gcpgp-opt tune`: study gcpgp-opt-tune, trial 9 (CLS-NR 0.9771, TPI [m] 0.9651) on 8 real dev egos, 8 synthetic-intersections seed 7
# use: gcpgp-opt benchmark --planners gcpgp-opt --planner-config gcpgp-opt=/tmp/d21/mo16/tuned.yaml
# The tuned config is WORSE than the shipped one on CLS-NR beyond the CI, on 16 validation scenarios the study never saw (95 % paired bootstrap CI).
cost:
  progress_reference_min_fraction: 0.8367568199027146
  weights:
    comfort: 0.39331498830817896
    consistency: 0.07210671120652512
    mode_probability: 2.03688048522148
    progress: 1.9912450878841992
    route_deviation: 1.1235694301529233
    speed_limit: 1.214403244223954
    ttc: 1.188669158844347
gates:
  collision_margin_m: 0.3490249237978402
  margin_horizon_s: 2.7086355178786468
selector:
  hysteresis: 0.057322654469569176
speed_qp:
  time_gap_s: 1.4747689975277276
  w_a: 4.078487529352793
  w_j: 0.7716757882517127
  w_v: 4.04334264773573
tail:
  previous_weight: 0.9561522257812598
  station_weight: 2.152170107940673
