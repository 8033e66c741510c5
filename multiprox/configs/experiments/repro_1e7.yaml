# The reproduction at the paper's budget (issue "Train at the paper's budget", item 3): circle
# crossing, 15 humans, one robot, AttnGraph `small` with the CPU settings of cpu_repro.yaml, 1e7
# environment steps per run (the paper's budget), base and R_p first, then R_d and R_v, 3 seeds.
# Frame: heading (the default, docs/environment.md). Progress weight 2, CrowdNav++'s pot_factor
# for holonomic robots (the code base the paper's simulator and AttnGraph come from), not eq. 6's
# implicit 1: the potential-weight comparison (docs/results.md, 2e6 steps, 3 seeds) found R_p's
# success at 0.33 +- 0.09 against base's 0.65 with weight 1, and 0.73 +- 0.05 against 0.70 with
# weight 2, i.e. only weight 2 gives the "competitive success" the paper reports, so the paper's
# claim is tested there; the weight-1 trade-off is the lambda sweep's (lambda_small.yaml).
# About 80-100 min per run on one free core: the runs are resumable and their folders
# (checkpoints included) are committed under results/repro_1e7.
#
#   multiprox sweep configs/experiments/repro_1e7.yaml --workers 2 --out results/repro_1e7 \
#       --only=-base- --only=-proxemic-
name: repro_1e7
description: "Paper budget (1e7 steps, progress weight 2): circle crossing, AttnGraph small, base vs R_p (vs R_d, R_v), 3 seeds"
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
    snapshot_every: 500  # model-only snapshots, about every 1e6 steps (a runtime key: runs already done are unchanged)
    progress_bar: false
    tensorboard: false
grid:
  reward.social: [base, proxemic, distance, velocity]
seeds: [0, 1, 2]
eval:
  episodes: 100
  seed: 10000
output:
  dir: results/repro_1e7
  name: "cc15-attngraph_small-{reward.social}"
figure:
  kind: table
  title: "Paper budget (1e7 steps, AttnGraph small, circle crossing, 15 humans): mean ± std over 3 seeds"
resources:
  num_cpus: 1
  num_gpus: 0
