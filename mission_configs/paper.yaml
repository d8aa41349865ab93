# The paper's mission (Yun et al., section IV and its parameter table), with the values
# docs/model.md fixes where the paper is silent. Every key is validated: an unknown
# or misspelt key is an error.
map:
  width_m: 2400          # x east
  height_m: 2400         # y north; origin at the south-west corner
  origin:                # the south-west corner on the globe (decision)
    lat_deg: 37.5
    lon_deg: 127.0
    alt_m: 0.0
fleet:
  num_agents: 4          # M
  num_non_agents: 3      # K
  cruise_speed_mps: 5.5556   # 20 km/h: alpha is one minute of flight
  survey_altitude_m: 50.0    # agent i flies at 50 + 5 i m (decision)
  altitude_step_m: 5.0
  non_agent_distance_m: 750.0  # non-agent UAVs hover 750 m from the centre
  non_agent_resolution_p: 1080 # decision
  non_agent_failure_prob: 0.03 # per step, permanent
users:
  num_users: 25          # N, uniform random per episode
  random_walk_sigma_m: 0.0   # 0 = static users (paper)
episode:
  step_s: 60.0           # one decision step
  num_steps: 40          # T = 40 min
actions:
  alpha_m: 333.0
  beta_m: 236.0
camera:
  resolutions_p: [720, 1080, 2160]
  base_radius_m: 500.0   # R(720p); R(q) = 500 sqrt(720/q) (decision)
  base_power_w: 5.0      # e^c at 720p, scaled by R(q)/R(720p)
energy:
  hover_power_w: 128.89  # v = 0 km/h
  cruise_power_w: 170.32 # v = 20 km/h, linear in between
  battery_wh: 100.0      # usable capacity (decision)
  reserve_wh: 20.0       # kept beyond the usable 100 Wh: the way home from the farthest corner
                         # (1.7 km at cruise, 14.4 Wh) and the landing; the MDP never sees it
reward:
  rho_e1: 1.0
  rho_e2: 1.0
  rho_c: 1.0
  rho_u: 3.0
  overlap_threshold: 0.5 # omega_th
protocol:
  fixed_layout: false    # true = the paper's test protocol
  layout_seed: 2021
sim:
  gps_noise_sigma_m: 0.0
  detection_noise_sigma_m: 0.0
  max_accel_mps2: 3.0
  max_climb_mps: 3.0
  max_yaw_rate_dps: 90.0
  ground_station_sysid: 250
  packet_loss_pct: 0.0
  mesh_loss_pct: 0.0
  latency_ms: 0.0
  link_cuts: []
  battery_faults: []
  gps_fix_losses: []
  gps_fix_after_s: null  # warm-up in vehicle seconds; null: as the real stack
  home_after_s: null     #   (ArduPilot 10 / 20 / 40 s, PX4 2 / 3 / 5 s)
  ekf_ready_after_s: null
  camera: true           # each vehicle carries a MAVLink camera (component 100)
  pad_spacing_m: 10.0    # the agents' launch pads, this far apart along the east
