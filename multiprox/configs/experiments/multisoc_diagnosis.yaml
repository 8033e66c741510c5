# Why MultiSoc (one robot) learns slower than AttnGraph with the same settings
# (docs/results.md, "MultiSoc and several robots"): the multisoc_single base runs with one of
# MultiSoc's two sampling mechanisms turned off, 2.56e5 env-step updates x 250 = 5.12e5 steps,
# seed 0. Compare with the multisoc_single base runs' snapshots/update_000250.pt (5.12e5 steps,
# evaluated on the same 100 episodes) and the training success of potential_weight's AttnGraph
# base runs at the same steps (docs/results.md).
#   - gn false: no Gumbel noise in the edge sampling (deterministic edges in training too)
#   - mt 1e-06: almost no hard edge mask in hop 2 (every detected human with a sample weight
#     above 1e-6 reaches the graph attention; the mask must lie in (0, 1))
#
#   multiprox sweep configs/experiments/multisoc_diagnosis.yaml --workers 1 --out results/multisoc_diagnosis
name: multisoc_diagnosis
description: "MultiSoc one robot, base: without Gumbel noise, without the hard mask (5.1e5 steps, seed 0)"
base:
  env:
    scenario: circle_crossing
    num_humans: 15
    num_robots: 1
  policy:
    network: multisoc
    preset: small
  reward:
    potential_weight: 2.0
  train:
    total_steps: 512000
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
    snapshot_every: 250  # model-only snapshots, every 5.1e5 steps (a runtime key)
    torch_threads: 1
    update_threads: 1
    numba_threads: 1
    progress_bar: false
    tensorboard: false
grid:
  variant:
    policy.sizes.mask_threshold: [0.1, 1.0e-6]
    policy.sizes.gumbel_noise: [false, true]
seeds: [0]
eval:
  episodes: 100
  seed: 10000
output:
  dir: results/multisoc_diagnosis
  name: "cc15-multisoc_small-base-mt{policy.sizes.mask_threshold}-gn{policy.sizes.gumbel_noise}"
figure:
  kind: table
  title: "MultiSoc small, one robot, base, 5.1e5 steps: sampling mechanisms off"
resources:
  num_cpus: 1
  num_gpus: 0
