# Search space of `gcpgp-opt tune` (gcpgp_opt.tuning.space): each entry is a dotted key of configs/gcpgp_opt.yaml
# and the values a trial may give it. Every key and both ends of every range are applied to the base config before
# any trial runs; an unknown key, an empty or reversed range or a value the config refuses is a one-line error.
#   float (default):  {low: A, high: B}            uniform in [A, B]; add `log: true` for log-uniform (A > 0),
#                                                  or `step: S` for a grid A, A + S, ...
#   int:              {type: int, low: A, high: B}  (optional `step`, `log`)
#   categorical:      {choices: [x, y, ...]}        strings, numbers or true / false
# The shipped space: the seven cost weights, the margin gate, the selector hysteresis, the speed-QP tracking and
# gap weights and the learned tail's weights (units as in configs/gcpgp_opt.yaml).
parameters:
  cost.weights.progress: {low: 1.0, high: 10.0}
  cost.weights.ttc: {low: 1.0, high: 10.0}
  cost.weights.comfort: {low: 0.1, high: 5.0, log: true}
  cost.weights.speed_limit: {low: 1.0, high: 8.0}
  cost.weights.route_deviation: {low: 0.1, high: 3.0, log: true}
  cost.weights.mode_probability: {low: 0.05, high: 3.0, log: true}
  cost.weights.consistency: {low: 0.05, high: 4.0, log: true}
  cost.progress_reference_min_fraction: {low: 0.7, high: 1.0}
  gates.collision_margin_m: {low: 0.1, high: 0.6}
  gates.margin_horizon_s: {low: 1.0, high: 4.0}
  selector.hysteresis: {low: 0.0, high: 0.1}
  speed_qp.w_v: {low: 2.0, high: 30.0, log: true}
  speed_qp.w_a: {low: 0.3, high: 5.0, log: true}
  speed_qp.w_j: {low: 0.5, high: 10.0, log: true}
  speed_qp.time_gap_s: {low: 0.6, high: 1.6}
  tail.previous_weight: {low: 0.5, high: 0.97}
  tail.station_weight: {low: 1.0, high: 20.0, log: true}
