# MultiSoc against AttnGraph with one robot (the one-robot case of the multi-robot network):
# circle crossing, 15 humans, the `small` presets with the CPU settings of cpu_repro.yaml,
# progress weight 2 (repro_1e7.yaml), 2e6 environment steps, base vs R_p, 3 seeds = 6 runs.
# The AttnGraph rows are the weight-2 runs of potential_weight.yaml (results/potential_weight):
# their settings are these but for policy.network (tests/test_experiment_reuse.py pins it),
# so both networks meet the same 100 shared evaluation episodes (eval seed 10000).
# One torch and one numba thread per run: two runs share a 2-core machine.
#
#   multiprox sweep configs/experiments/multisoc_single.yaml --workers 2 --out results/multisoc_single
name: multisoc_single
description: "MultiSoc vs AttnGraph (potential_weight's pw2 runs), one robot, cc15, base vs R_p, 2e6 steps"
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
    snapshot_every: 250  # model-only snapshots, every 5.1e5 steps (a runtime key)
    torch_threads: 1
    update_threads: 1
    numba_threads: 1
    progress_bar: false
    tensorboard: false
grid:
  reward.social: [base, proxemic]
seeds: [0, 1, 2]
eval:
  episodes: 100
  seed: 10000
output:
  dir: results/multisoc_single
  name: "cc15-multisoc_small-{reward.social}"
figure:
  kind: table
  title: "MultiSoc small, one robot, circle crossing, 15 humans (100 episodes, mean ± std over 3 seeds, 2e6 steps)"
resources:
  num_cpus: 1
  num_gpus: 0
