# The corridor on the CPU: AttnGraph and MultiSoc `small`, one robot, 15 humans, base vs R_p,
# the CPU settings of cpu_repro.yaml, progress weight 2, 2e6 environment steps, 3 seeds = 12 runs.
#
#   multiprox sweep configs/experiments/corridor_small.yaml --workers 2 --out results/corridor_small
name: corridor_small
description: "Corridor, 15 humans: AttnGraph vs MultiSoc small, base vs R_p, 2e6 steps"
base:
  env:
    scenario: corridor
    num_humans: 15
    num_robots: 1
  policy:
    preset: small
  reward:
    potential_weight: 2.0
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
    snapshot_every: 250
    torch_threads: 1
    update_threads: 1
    numba_threads: 1
    progress_bar: false
    tensorboard: false
grid:
  policy.network: [attngraph, multisoc]
  reward.social: [base, proxemic]
seeds: [0, 1, 2]
eval:
  episodes: 100
  seed: 10000
output:
  dir: results/corridor_small
  name: "corridor15-{policy.network}_small-{reward.social}"
figure:
  kind: table
  title: "Corridor, 15 humans, one robot (100 episodes, mean ± std over 3 seeds, 2e6 steps)"
resources:
  num_cpus: 1
  num_gpus: 0
