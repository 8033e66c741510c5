# CPU-budget reproduction (issue: docs/results.md): circle crossing with the paper's 15 humans,
# AttnGraph `small` preset, one robot, base against R_p (and R_d, R_v with --only), 3 seeds,
# 1e6 environment steps each, the small preset's training settings (docs/training.md), evaluated
# on the shared 100-episode set.
#
#   multiprox sweep configs/experiments/cpu_repro.yaml --workers 2
name: cpu_repro
description: "CPU budget: circle crossing, AttnGraph small, base vs R_p (vs R_d, R_v), 3 seeds"
base:
  env:
    scenario: circle_crossing
    num_humans: 15
    num_robots: 1
  policy:
    network: attngraph
    preset: small
  train:
    total_steps: 1000000
    num_worlds: 32
    rollout_steps: 64
    chunk_len: 16
    lr: 3.0e-4
    clip: 0.2
    epochs: 4
    minibatches: 4
    entropy_coef: 0.0
    value_norm: true
    checkpoint_every: 50
    progress_bar: false
    tensorboard: false
grid:
  reward.social: [base, proxemic, distance, velocity]
seeds: [0, 1, 2]
eval:
  episodes: 100
  seed: 10000
output:
  dir: runs/experiments/cpu_repro
  runs: runs/cpu_repro
  name: "cc15-attngraph_small-{reward.social}"
figure:
  kind: table
  title: "CPU budget (1e6 steps, AttnGraph small, circle crossing, 15 humans): mean ± std over 3 seeds"
resources:
  num_cpus: 1
  num_gpus: 0
