# A first flight on real SITL vehicles (README, "Fly real autopilots"): the paper's fleet and its
# 25 users, which the shipped policies were trained for, on a 600 m map with moves and coverage to
# match, three 20 s decision steps at 20-35 m, a minute or two in all. Every other value is
# paper.yaml's (the defaults of acr_flight.config).
map:
  width_m: 600.0
  height_m: 600.0
fleet:
  survey_altitude_m: 20.0
  non_agent_distance_m: 150.0
actions:
  alpha_m: 80.0
  beta_m: 57.0
camera:
  base_radius_m: 200.0
episode:
  step_s: 20.0
  num_steps: 3
