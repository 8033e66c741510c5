# lambda sensitivity (the paper's ablation): SR, MD, SC_0.45 and TTC versus the weight lambda of the
# proxemic reward (paper default 15), both networks, circle crossing, N_h = 15.
# 2 networks x 6 values x 3 seeds = 36 runs.
name: lambda
description: "SR, MD, SC_0.45, TTC vs reward.proxemic.lam, both networks, circle crossing"
base: ../paper/circle_crossing_{policy.network}_proxemic.yaml
grid:
  network:
    policy.network: [attngraph, multisoc]
  reward.proxemic.lam: [0, 5, 10, 15, 20, 30]
seeds: [0, 1, 2]
eval:
  episodes: 100
  seed: 10000
output:
  dir: runs/experiments/lambda
  name: "{network}-proxemic-lam{reward.proxemic.lam}"   # -> multisoc-proxemic-lam15-s2
figure:
  kind: curves
  x: reward.proxemic.lam
  xlabel: "$\\lambda$"
  series: network           # AttnGraph and MultiSoc on the same panels
  metrics: [SR, MD, SC_0.45, TTC]
resources:
  num_cpus: 2
  num_gpus: auto
