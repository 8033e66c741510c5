# Crowd size (the paper's crowd-size ablation): SR, MD, SC_0.45 and TTC versus the number of humans N_h, with and
# without the proxemic reward R_p, for both networks on circle crossing.
# 2 networks x 2 rewards x 5 crowd sizes x 3 seeds = 60 runs.
name: crowd_size
description: "SR, MD, SC_0.45, TTC vs N_h in {5..25}, base vs R_p, both networks, circle crossing"
base: ../paper/circle_crossing_{policy.network}_{reward.social}.yaml
grid:
  network:
    policy.network: [attngraph, multisoc]
  reward.social: [base, proxemic]
  env.num_humans: [5, 10, 15, 20, 25]
seeds: [0, 1, 2]
eval:
  episodes: 100
  seed: 10000
output:
  dir: runs/experiments/crowd_size
  name: "{network}-{reward.social}-nh{env.num_humans}"   # -> attngraph-proxemic-nh10-s0
figure:
  kind: curves
  x: env.num_humans
  xlabel: "number of humans $N_h$"
  series: reward.social     # one curve per reward (base, R_p), std band over seeds
  facet: network            # one figure per network
  metrics: [SR, MD, SC_0.45, TTC]
resources:
  num_cpus: 2
  num_gpus: auto
