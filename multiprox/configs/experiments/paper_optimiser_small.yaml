# A screen of the paper's optimiser settings on the small network (issue "Settle what R_p does",
# item 3): every other run trains with the CPU settings (lr 3e-4, clip 0.2, 4 epochs x 4
# minibatches); the paper's are lr 5e-5, clip 0.07, 3 epochs x 2 minibatches, 6x smaller steps
# and 2.7x fewer gradient steps per update. AttnGraph small, circle crossing, 15 humans, progress
# weight 2, the CPU rollout (32 worlds x 64 steps, value normalisation), 2e6 steps, seed 0,
# base and R_p. If it learns, 3 seeds at 1e7 are the next runs.
#
#   multiprox sweep configs/experiments/paper_optimiser_small.yaml --workers 2 --out results/paper_optimiser_small
name: paper_optimiser_small
description: "The paper's optimiser settings (lr 5e-5, clip 0.07, 3x2) on AttnGraph small, cc15, base vs R_p, 2e6 steps, seed 0"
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
    total_steps: 2000000
    num_worlds: 32
    rollout_steps: 64
    chunk_len: 16
    lr: 5.0e-5
    clip: 0.07
    epochs: 3
    minibatches: 2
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
  reward.social: [base, proxemic]
seeds: [0]
eval:
  episodes: 500
  seed: 10000
output:
  dir: results/paper_optimiser_small
  name: "cc15-attngraph_small-{reward.social}-paperopt"
figure:
  kind: table
  title: "Paper optimiser settings on AttnGraph small (500 episodes, seed 0, 2e6 steps)"
resources:
  num_cpus: 1
  num_gpus: 0
