# Progress weight (issue "Fidelity"): CrowdNav++ multiplies the progress reward d_{t-1} - d_t by
# pot_factor = 2 for holonomic robots, eq. 6 of the paper shows no factor (reward.potential_weight,
# default 1). With a weight of 1, going straight through the crowd loses 54% (circle crossing) of
# the progress reward to R_p at lambda = 15; does weight 2 close the R_p success gap?
# AttnGraph small, circle crossing, 15 humans, the CPU settings of cpu_repro.yaml, 2e6 steps,
# base vs R_p x weight {1, 2} x 3 seeds = 12 runs (about 20 min each on one core).
#
#   multiprox sweep configs/experiments/potential_weight.yaml --dry-run
#   multiprox sweep configs/experiments/potential_weight.yaml --workers 2
name: potential_weight
description: "reward.potential_weight 1 (eq. 6) vs 2 (CrowdNav++), base vs R_p, AttnGraph small, cc15"
base:
  env:
    scenario: circle_crossing
    num_humans: 15
    num_robots: 1
  policy:
    network: attngraph
    preset: small
  train:
    total_steps: 2000000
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
  reward.social: [base, proxemic]
  reward.potential_weight: [1.0, 2.0]
seeds: [0, 1, 2]
eval:
  episodes: 100
  seed: 10000
output:
  dir: runs/experiments/potential_weight
  runs: runs/potential_weight
  name: "cc15-attngraph_small-{reward.social}-pw{reward.potential_weight}"
figure:
  kind: table
  title: "Progress weight 1 vs 2 (100 episodes, mean ± std over 3 seeds, 2e6 steps)"
resources:
  num_cpus: 1
  num_gpus: auto
