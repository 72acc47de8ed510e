# The paper's set-up: 3 clusters of opponents, 3 corner-kick formations, 14 teams,
# played by the synthetic backend. True success rates follow the paper's Table 1
# (the cluster averages) and Table 2 (two teams whose own best formation differs from
# their cluster's), so the campaign ends with the paper's association:
#   cluster 1 -> F2, cluster 2 -> F3, cluster 3 -> F1.
campaign: paper
description: Henrio et al., corner-kick formations against JapanOpen clusters (synthetic)
seed: 2016

formations:
  - {name: F1}
  - {name: F2}
  - {name: F3}

backend:
  name: synthetic
  params:
    duration_s: 0.2         # simulated wall time of one game

games:
  corner_kicks: 37
  success: [goal]

decision:
  prior: [2, 2]
  mass: 0.95
  rope: [-0.015, 0.015]
  rule: paper
  allocation: blocks
  block_games: 10
  goal: best
  max_games: 600

per_team: true

bus:
  listen: ["tcp/127.0.0.1:7447"]

store:
  path: paper.db

opponents:
  # Cluster 1 (3 teams): F2 best, HDI about [0.203, 0.237]; F1 and F3 close together.
  - {name: Ri-one_A_2015, cluster: "1", true_rates: {F1: 0.250, F2: 0.145, F3: 0.115}}
  - {name: JO-C1-T2,      cluster: "1", true_rates: {F1: 0.060, F2: 0.258, F3: 0.110}}
  - {name: JO-C1-T3,      cluster: "1", true_rates: {F1: 0.060, F2: 0.257, F3: 0.120}}
  # Cluster 2 (10 teams, helios-base-like defences): F3 best, about [0.531, 0.571].
  - {name: A_TSU_BI-2014, cluster: "2", true_rates: {F1: 0.200, F2: 0.245, F3: 0.080}}
  - {name: Agent2D-3.1.1, cluster: "2", true_rates: {F1: 0.200, F2: 0.268, F3: 0.603}}
  - {name: Agent2D-3.0.0, cluster: "2", true_rates: {F1: 0.200, F2: 0.268, F3: 0.603}}
  - {name: JO-C2-T4,      cluster: "2", true_rates: {F1: 0.190, F2: 0.270, F3: 0.600}}
  - {name: JO-C2-T5,      cluster: "2", true_rates: {F1: 0.210, F2: 0.266, F3: 0.606}}
  - {name: JO-C2-T6,      cluster: "2", true_rates: {F1: 0.200, F2: 0.268, F3: 0.603}}
  - {name: JO-C2-T7,      cluster: "2", true_rates: {F1: 0.195, F2: 0.270, F3: 0.600}}
  - {name: JO-C2-T8,      cluster: "2", true_rates: {F1: 0.205, F2: 0.266, F3: 0.606}}
  - {name: JO-C2-T9,      cluster: "2", true_rates: {F1: 0.200, F2: 0.268, F3: 0.603}}
  - {name: JO-C2-T10,     cluster: "2", true_rates: {F1: 0.200, F2: 0.268, F3: 0.603}}
  # Cluster 3 (Ri-one_B 2015 alone): F1 best, about [0.471, 0.512].
  - {name: Ri-one_B_2015, cluster: "3", true_rates: {F1: 0.491, F2: 0.225, F3: 0.150}}
