# The readings of R_p's difference (issue "Settle what R_p does", item 3): AttnGraph small, circle
# crossing, 15 humans, the CPU settings of cpu_repro.yaml, progress weight 2, 2e6 steps, 3 seeds.
#   state   r = -lam (C_t - C_{t-1}), C_{t-1} from the previous state (eq. 5 as implemented)
#   pose    r = -lam (C(pose_t, H_t) - C(pose_{t-1}, H_t)): the robot's own motion on the current map
#   shaping r = -lam (gamma C_t - C_{t-1}), refunded at a terminal step: exact potential-based
#           shaping with Phi = -lam C, which by theory changes no optimal policy (docs/rewards.md)
# The base and `state` rows are potential_weight.yaml's weight-2 runs (results/potential_weight):
# their settings are these but for reward.proxemic.difference (tests/test_experiment_reuse.py pins
# it), so only `pose` and `shaping` are trained here: 2 x 3 = 6 runs, about 20 min each on a free core.
#
#   multiprox sweep configs/experiments/proxemic_variants.yaml --workers 2 --out results/proxemic_variants
name: proxemic_variants
description: "R_p readings: pose and exact shaping (state and base: potential_weight's pw2 runs), AttnGraph small, cc15, 2e6 steps"
base:
  env:
    scenario: circle_crossing
    num_humans: 15
    num_robots: 1
  policy:
    network: attngraph
    preset: small
  reward:
    social: proxemic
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
  reward.proxemic.difference: [pose, shaping]
seeds: [0, 1, 2]
eval:
  episodes: 500
  seed: 10000
output:
  dir: results/proxemic_variants
  name: "cc15-attngraph_small-proxemic_{reward.proxemic.difference}"
figure:
  kind: table
  title: "R_p readings (500 episodes, mean ± std over 3 seeds, 2e6 steps, AttnGraph small, cc15)"
resources:
  num_cpus: 1
  num_gpus: 0
