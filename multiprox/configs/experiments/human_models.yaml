# Robustness to the human model (issue 15; the paper asserts that "DRL policies are reasonably
# robust to the simulator choice (e.g. social forces)" but trains and evaluates on ORCA only).
# Training grid: AttnGraph `small`, one robot, circle crossing with 15 humans, base vs R_p,
# trained on ORCA crowds and on social-force crowds (humans blind to the robot in both, the
# CrowdNav++ / MultiSoc default), 3 seeds, 2e6 steps each with the settings of
# potential_weight.yaml at reward.potential_weight 1 (eq. 6): the six ORCA runs are exactly that
# sweep's base-pw1 / proxemic-pw1 runs (same config), so copying those run folders in as
# runs/cc15-attngraph_small-orca-{base,proxemic}-s{0,1,2} leaves the six social-force runs to train.
# 2 crowds x 2 rewards x 3 seeds = 12 runs.
#
#   multiprox sweep configs/experiments/human_models.yaml --dry-run
#   multiprox sweep configs/experiments/human_models.yaml --workers 2
#
# The sweep evaluates every run on the crowd it was trained with. The cross evaluation (every
# policy against ORCA blind to robots, ORCA that sees robots, and social force) is three
# `multiprox eval` commands over the run folders, one per crowd: docs/experiments.md
# ("Human models").
name: human_models
description: "AttnGraph small, base vs R_p, trained on ORCA and on social-force crowds, 3 seeds"
base:
  env:
    scenario: circle_crossing
    num_humans: 15
    num_robots: 1
  policy:
    network: attngraph
    preset: small
  reward:
    potential_weight: 1.0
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
  env.human_model: [orca, social_force]
  reward.social: [base, proxemic]
seeds: [0, 1, 2]
eval:
  episodes: 100
  seed: 10000
output:
  dir: runs/experiments/human_models
  runs: runs/human_models
  name: "cc15-attngraph_small-{env.human_model}-{reward.social}"
figure:
  kind: table
  title: "Trained and evaluated on the same crowd (2e6 steps, AttnGraph small, circle crossing, 15 humans)"
resources:
  num_cpus: 1
  num_gpus: 0
