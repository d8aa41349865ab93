# The paper's mission with its 25 users in 4 tight groups (issue 14): each group's centre is
# uniform at least 300 m inside the map, its users Gaussian around it (sigma 100 m per axis),
# so R(2160p) = 289 m holds most of a group and resolution pays. Every other value is
# paper.yaml's (the defaults of acr_flight.config).
users:
  num_users: 25
  random_walk_sigma_m: 0.0
  layout: clustered
  clusters:
    count: 4
    sigma_m: 100.0
    margin_m: 300.0
