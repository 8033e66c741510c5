# Isotropic versus anisotropic R_p (the paper's ablation): all metrics plus the front/back intrusion
# shares SC^F_0.45 and SC^B_0.45, both networks, circle crossing.
# 2 networks x 2 rewards x 3 seeds = 12 runs; the 6 isotropic ones are Table I's circle-crossing
# R_p runs (same names, same configs, same run folders under runs/paper), trained once.
name: iso_aniso
description: "R_p isotropic vs anisotropic, both networks, circle crossing"
base: ../paper/circle_crossing_{policy.network}_{reward.social}.yaml
grid:
  network:
    policy.network: [attngraph, multisoc]
  reward.social: [proxemic, proxemic_anisotropic]
seeds: [0, 1, 2]
eval:
  episodes: 100
  seed: 10000
output:
  dir: runs/experiments/iso_aniso
  runs: runs/paper      # run folders shared with table1: the 6 isotropic R_p runs are reused
  name: "circle_crossing-{network}-{reward.social}"   # -> circle_crossing-multisoc-proxemic_anisotropic-s1
figure:
  kind: table
  title: "Isotropic vs anisotropic R_p (circle crossing, 100 episodes, mean ± std over 3 seeds)"
resources:
  num_cpus: 2
  num_gpus: auto
