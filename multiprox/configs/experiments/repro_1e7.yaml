# The reproduction at the paper's budget (issue "Train at the paper's budget", item 3): circle
# crossing, 15 humans, one robot, AttnGraph `small` with the CPU settings of cpu_repro.yaml, 1e7
# environment steps per run (the paper's budget), base and R_p first, then R_d and R_v, 3 seeds.
# Frame: heading (the default, docs/environment.md); progress weight 1 (eq. 6; the
# potential-weight comparison in docs/results.md found weight 2 trades R_p's social gains away,
# not a setting the paper states). About 80-100 min per run on one free core: the runs are
# resumable and their folders (checkpoints included) are committed under results/repro_1e7.
#
#   multiprox sweep configs/experiments/repro_1e7.yaml --workers 2 --out results/repro_1e7 \
#       --only=-base- --only=-proxemic-
name: repro_1e7
description: "Paper budget (1e7 steps): circle crossing, AttnGraph small, base vs R_p (vs R_d, R_v), 3 seeds"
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
