# gcpgp-opt planner settings: GC-PGP candidates + rule-based proposals -> cost-based selector -> path QP -> speed QP
# -> (CasADi) -> ruckig. Loaded into gcpgp_opt.opt.config.GCPGPOptConfig, whose field types declare the valid
# ranges (unknown keys / wrong types / bad ranges: one-line ConfigError); every number has its unit in the
# comment. Override keys from the command line with
# `gcpgp-opt benchmark --planner-config gcpgp-opt=MY.yaml` or in Python with build_planner("gcpgp-opt", **{"a.b": v}).
# How the shipped values were chosen and measured: results/README.md and CHANGELOG.md.
horizon_s: 8.0               # [s] output horizon (nuPlan needs >= 8 s)
dt_s: 0.1                    # [s] output step (81 samples)
reference_ds_m: 0.5          # [m] route reference-path resampling

predictor:
  enabled: true              # GC-PGP modes as candidates (load failure: an error unless --allow-predictor-fallback)
  variant: gcpgp             # predictor registry name (hard route mask)
  checkpoint: pgp-real       # a shipped checkpoint (checkpoints/<name>/model.pt) or a weights path; "" = the variant's own
  probability_floor: 0.001   # [-] floor of mode probabilities in the log-probability term
  rule_based_probability: 0.1  # [-] probability given to non-predictor candidates
  max_modes: 6               # [-] most probable modes kept as candidates
  common_random_numbers: true  # [bool] the predictor draws its samples with the same seed every step (modes
                               # change only where the scene does: a steadier tail; the paper's GC-PGP re-seeds)

forecast:
  mode: lane_following       # constant_velocity (PDM-Closed's) | lane_following (constant speed along the lane)
  radius_m: 60.0             # [m] objects considered around the ego centre
  max_vehicles: 50           # [-]
  max_pedestrians: 25        # [-]
  max_bicycles: 10           # [-]
  max_static: 50             # [-]
  red_light_depth_m: 2.0     # [m] red-light box length at the connector entry
  lane_max_lateral_m: 1.5    # [m] lane match: distance from the centreline
  lane_max_heading_rad: 0.6  # [rad] lane match: heading error
  lane_min_speed_mps: 1.0    # [m/s] slower tracks keep the constant-velocity path
  lane_yaw_window_s: 0.5     # [s] yaw-rate history that picks the successor at a split
  lane_offset_decay_s: 2.0   # [s] the lateral offset from the centreline decays over this
  lane_junctions_only: false # [bool] true: only objects in junctions / on connectors / turning follow their lane
  lane_turning_yaw_rate_radps: 0.1  # [rad/s] yaw rate that counts as turning
  accel_decay_s: 0.0         # [s] moving vehicles' current acceleration decays over this (0 = constant speed) ...
  accel_window_s: 2.0        # [s] ... the least-squares slope of their speed over this much history

candidates:
  lateral_offsets_m: [-1.0, 0.0, 1.0]          # [m] centreline offsets (left +)
  speed_fractions: [0.2, 0.4, 0.6, 0.8, 1.0]   # [-] IDM target speed / speed limit
  default_speed_limit_mps: 15.0                # [m/s] lanes without a limit
  idm_min_gap_m: 1.0                           # [m] IDM s0
  idm_headway_s: 1.5                           # [s] IDM T
  idm_accel_max_mps2: 1.5                      # [m/s^2] IDM a_max
  idm_decel_max_mps2: 3.0                      # [m/s^2] IDM b
  idm_exponent: 10.0                           # [-] IDM delta (PDM)
  rule_based: true                             # [bool] PDM proposals as candidates (false: gcpgp-opt-learned-only)
  previous_plan: true                          # [bool] previous executed plan shifted to now
  mode_centerline: true                        # [bool] GC-PGP modes' speed profiles also along the route centreline
  previous_blend_s: 2.0                        # [s] pose offset of the shifted plan decays over this
  emergency_decel_mps2: 3.5                    # [m/s^2] emergency-stop candidate deceleration
  window_roadblocks: 30                        # [-] centreline search window
  path_step_m: 0.5                             # [m] centreline vertex spacing

gates:
  collision_margin_m: 0.3       # [m] ego box inflated by this for the margin gate
  margin_horizon_s: 3.0         # [s] look-ahead of the margin gate
  static_collision_score: 0.5   # [-] gate value of an at-fault hit on a static object
  direction_compliant_m: 2.0    # [m] wrong-way distance for gate 1
  direction_partial_m: 6.0      # [m] wrong-way distance for gate 0.5

cost:
  weights:                      # [-] each term is a cost in [0, 1]
    progress: 5.0           # [-]
    ttc: 5.0                # [-]
    comfort: 0.5            # [-] (low: ruckig + the limits make the executed plan comfortable anyway)
    speed_limit: 4.0        # [-]
    route_deviation: 1.0    # [-]
    mode_probability: 0.5   # [-]
    consistency: 0.5        # [-]
  ttc_shifts_s: [0.0, 0.3, 0.6, 0.9]  # [s] constant-velocity look-ahead of the TTC term
  progress_min_m: 0.1                 # [m] best progress below this -> full progress for all
  speed_tolerance_mps: 2.23           # [m/s] overspeed normaliser (nuPlan)
  route_deviation_scale_m: 2.0        # [m] mean |lateral offset| saturating the term
  consistency_scale_m: 6.0            # [m] mean distance to the previous plan saturating the term
  consistency_horizon_s: 8.0          # [s] compared part of the previous plan (weighted by time)
  progress_reference: predictor       # best: 1 - progress / best gated progress (PDM) | predictor: / the
                                      # modes' probability-weighted progress (the learned stand-in for the
                                      # expert nuPlan's progress metric divides by), floored at ...
  progress_reference_min_fraction: 0.95  # [-] ... this x the best gated progress

selector:
  rollout_steps: 40             # [-] 0.1 s steps of the controller rollout that is scored (4 s)
  hysteresis: 0.0               # [-] score margin needed to leave the previous plan (0: the best score; the
                                # previous plan keeps ties and its consistency term)
  emergency_ttc_s: 2.0          # [s] brake when the selection hits (at fault) within this ...
  emergency_max_speed_mps: 5.0  # [m/s] ... at or below this ego speed
  final_check: true             # [bool] re-gate the smoothed plan on a controller rollout
  max_retries: 2                # [-] next-best candidates tried when it fails
  final_check_horizon_s: 2.0    # [s] the final check's at-fault collisions count only this early (later: re-planned)

limits:                         # executed-plan limits checked by violations.* every step
  v_max_mps: 25.0               # [m/s]
  a_max_mps2: 2.0               # [m/s^2]
  a_min_mps2: -4.0              # [m/s^2]
  j_max_mps3: 4.0               # [m/s^3]
  lat_accel_max_mps2: 4.0       # [m/s^2]
  curvature_max_1pm: 0.3        # [1/m]
  tolerance: 0.001              # [-] relative slack of the checks
  emergency_a_min_mps2: -6.0    # [m/s^2] emergency-stop deceleration (checked instead of a_min when braking hard)
  emergency_j_max_mps3: 10.0    # [m/s^3] emergency-stop |jerk| (checked instead of j_max when braking hard)

path_qp:
  enabled: true
  n_knots: 41                   # [-]
  ds_options_m: [0.5, 1.0, 2.0, 3.0]  # [m] knot spacings, one persistent QP each
  clearance_m: 0.2              # [m] corridor shrink beyond half the ego width
  static_speed_mps: 0.5         # [m/s] slower objects shape the corridor
  max_steer_rad: 0.6            # [rad] road-wheel angle limit -> curvature tan(d)/L
  max_steer_rate_radps: 0.5     # [rad/s] road-wheel rate limit -> |l'''| bound
  dl_max: 1.0                   # [-] |dl/ds|
  lateral_blend_s: 2.5          # [s] the candidate's offset is approached from the ego's over this time ...
  lateral_blend_min_m: 8.0      # [m] ... or at least this distance (smoothstep; no swerve at speed)
  lat_accel_max_mps2: 3.0       # [m/s^2] path curvature <= this / v^2 (v: max(ego, candidate speed there)) ...
  kappa_margin_1pm: 0.01        # [1/m] ... but never below |reference curvature| + this
  reference_curvature_fraction: 0.9  # [-] a route reference curving more than this x tan(max_steer)/L is refitted
                                # by a smoothing spline (0 = never; kinked lanelet joins of recorded maps)
  reference_max_deviation_m: 0.5  # [m] ... that moves no centreline vertex farther than this
  reference_max_curvature_rate_1pm2: 0.001  # [1/m^2] ... or whose |dkappa/ds| exceeds this (a kinked join, a recorded
                                # lane's centimetre wiggles: curvature swings the path QP's knots miss; 0 = never) ...
  reference_rate_max_deviation_m: 0.05  # [m] ... a refit for the rate alone moves no vertex farther than this
  w_l: 1.0                      # [1/m^2]
  w_dl: 20.0                    # [-]
  w_ddl: 1000.0                 # [m^2]
  w_dddl: 50000.0               # [m^4]
  w_ref: 100.0                  # [1/m^2] pull to the selected candidate's offset
  osqp_max_iter: 2000           # [-] ADMM iteration cap per solve
  max_violation: 0.01           # [row units] accepted constraint violation

speed_qp:
  enabled: true
  w_s: 0.5                      # [1/m^2] pull to the candidate's station
  w_v: 10.0                     # [s^2/m^2] pull to the candidate's speed
  w_a: 1.0                      # [s^4/m^2]
  w_j: 3.0                      # [s^6/m^2]
  a_min_mps2: -3.0              # [m/s^2]
  a_max_mps2: 1.2               # [m/s^2] (low: the centre adds d (w^2 + alpha) in turns, nuPlan bound 2.40)
  j_max_mps3: 3.0               # [m/s^3]
  a_lat_max_mps2: 3.0           # [m/s^2] curvature speed limit
  v_curve_min_mps: 2.0          # [m/s] floor of the curvature limit
  yaw_rate_max_radps: 0.7       # [rad/s] curve speed limit omega / |kappa| (centre accel adds d omega^2)
  centre_accel_max_mps2: 1.8    # [m/s^2] a_max lowered so that a + d (omega^2 + alpha) stays below this
  standstill_gap_m: 1.0         # [m] gap to a stopped lead
  time_gap_s: 0.7               # [s] gap per lead speed
  gap_recovery_s: 4.0           # [s] a lead closer than the gap: its current gap opens to the full one over this (0 = at once)
  lead_braking: true            # [bool] a close lead measured braking brakes on in its bound (see lead_brake_*)
  lead_brake_min_mps2: 1.0      # [m/s^2] measured braking (its speed's least-squares slope over forecast.accel_window_s)
  lead_brake_headway_s: 1.5     # [s] ... counts while the gap is below standstill_gap_m + this x the ego speed
  lead_brake_horizon_s: 1.5     # [s] ... and is taken to go on this long (or to a stop), constant speed after
  stop_margin_m: 1.0            # [m] before red-light stop lines / path end
  route_end_decel_mps2: 2.0     # [m/s^2] the stop before the route end is planned once it needs this deceleration;
                                # until then the road is taken to go on (a recorded map ends where the recording does)
  crossing_margin_m: 2.0        # [m] before a crossing agent's occupied stretch
  crossing_time_buffer_s: 0.5   # [s] crossing window widening
  crossing_horizon_s: 4.0       # [s] only crossings starting within this are yielded to (CV forecasts)
  corridor_margin_m: 0.0        # [m] lateral margin for "on the path" (margins live in the gates)
  soft_stop_weight: 1000.0      # [1/m] L1 slack weight of the station upper bound (0 = hard)
  command_window: true          # [bool] keep the controller's first acceleration command near the measured one:
                                # the LQR commands command_gain x the plan's speed change over its 1 s look-ahead,
                                # so a plan leaving the measured acceleration at jerk j asks for a step of ~j/2 at once
  command_lookahead_s: 1.0      # [s] the controller's speed look-ahead
  command_gain: 0.9090909090909091  # [-] q / (q + r) of its speed loop (10 / 11)
  command_step_max_mps2: 0.9    # [m/s^2] command - measured acceleration, either way (j_max x (dt + tau_a))
  command_gap_loss_m: 1.0       # [m] a softened station bound keeps the window if it overruns by at most this more
  osqp_max_iter: 4000           # [-] ADMM iteration cap per solve
  max_violation: 0.01           # [row units] accepted constraint violation

ruckig:
  knot_times_s: [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]  # [s] tracked speed-QP knots
  limit_slack: 0.1              # [-] ruckig limits = QP limits x 1.1 (capped by limits)
  st_tolerance_m: 0.5           # [m] allowed excess over the ST upper bound

casadi:
  enabled: false                # [bool] optional kinematic-bicycle refinement
  max_cpu_time_s: 0.03          # [s] solver cap
  horizon_steps: 40             # [-] refined 0.1 s steps

initial_state:
  replan_velocity_deviation_mps: 0.5  # [m/s] |planned - measured| above this -> start from the measurement
  replan_position_deviation_m: 1.5    # [m] pose deviation above this -> start from the measurement

tail:                           # learned long-horizon tail (PDM-Hybrid split: drive the cost-based plan, forecast with the model)
  enabled: true                 # [bool] the most probable gated-in mode's stations (none gated in: a second
                                # selection, progress / the modes' expected progress) are the speed reference ...
  start_s: 3.0                  # [s] ... from this plan time on ...
  ramp_s: 1.0                   # [s] ... reached over this (smoothstep on the stations); the returned plan is the
                                # selected candidate smoothed again with it, the driven plan carries no tail
  progress_reference_min_fraction: 0.5  # [-] the second selection's progress floor x the best gated progress
  previous_weight: 0.9          # [-] weight of the previous tail in a first-order filter of the tail's speed
  station_weight: 5.0           # [1/m^2] station tracking of the speed QP from start_s on (0 = speed_qp.w_s)

safety:                         # gates on the returned plan: failing one -> straight braking (counted)
  max_heading_error_rad: 1.5708 # [rad] mean |plan heading - route heading| over its moving samples (pi/2: against the route)
  limit_factor: 1.5             # [-] plan speed / lateral acceleration / curvature above this x limits (a plan that cannot be driven)
