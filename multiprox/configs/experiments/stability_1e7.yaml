# The late-training question of the paper-budget runs (docs/results.md, "Paper budget"): at 1e7
# steps with the CPU settings (constant lr 3e-4, clip 0.2, 4 x 4 minibatches) PPO's approximate
# KL per update grows from 0.003 to 0.04-0.06 and all three R_p seeds declined after 5e6-8e6 steps. Do the
# usual stabilisers keep it? Each variant against the same config as repro_1e7.yaml (whose runs
# are the "neither" reference): a linearly annealed learning rate (train.anneal_lr) and an early
# stop of the update at an approximate KL of 1.5 x 0.02 (train.target_kl), base and R_p, seed 0
# first (4 runs, about 70 min each on one core).
#
#   multiprox sweep configs/experiments/stability_1e7.yaml --dry-run
#   multiprox sweep configs/experiments/stability_1e7.yaml --workers 2 --out results/stability_1e7
name: stability_1e7
description: "1e7 steps, progress weight 2: annealed lr or a KL early stop, base vs R_p (repro_1e7 is the reference)"
base:
  env:
    scenario: circle_crossing
    num_humans: 15
    num_robots: 1
  policy:
    network: attngraph
    preset: small
  reward:
    potential_weight: 2.0
  train:
    total_steps: 10000000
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
    snapshot_every: 500
    progress_bar: false
    tensorboard: false
grid:
  reward.social: [base, proxemic]
  stabiliser:
    train.anneal_lr: [true, false]
    train.target_kl: [null, 0.02]
seeds: [0]
eval:
  episodes: 100
  seed: 10000
output:
  dir: results/stability_1e7
  name: "cc15-attngraph_small-{reward.social}-anneal{train.anneal_lr}-kl{train.target_kl}"
figure:
  kind: table
  title: "1e7 steps, seed 0: annealed learning rate or KL early stop (AttnGraph small, circle crossing, 15 humans)"
resources:
  num_cpus: 1
  num_gpus: 0
