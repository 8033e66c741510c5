# The lambda question at the CPU budget (issue "Train at the paper's budget", item 4): does a
# smaller weight of R_p keep its social gains without its success loss? AttnGraph small, circle
# crossing, 15 humans, one robot, the training settings of potential_weight.yaml (2e6 steps),
# lambda in {3, 7.5, 15, 30} and base as the reference, 3 seeds = 15 runs (about 17-20 min each
# on one core). The base and lambda = 15 runs are the same configs as the potential-weight
# sweep's at reward.potential_weight 1: copy those run folders in to skip them (docs/results.md).
#
#   multiprox sweep configs/experiments/lambda_small.yaml --dry-run
#   multiprox sweep configs/experiments/lambda_small.yaml --workers 2 --out results/lambda_small
name: lambda_small
description: "R_p weight lambda in {3, 7.5, 15, 30} vs base, AttnGraph small, cc15, 2e6 steps"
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
    snapshot_every: 250  # model-only snapshots, about every 5e5 steps (a runtime key: runs already done are unchanged)
    progress_bar: false
    tensorboard: false
grid:
  reward:
    reward.social: [base, proxemic, proxemic, proxemic, proxemic]
    reward.proxemic.lam: [15.0, 3.0, 7.5, 15.0, 30.0]
seeds: [0, 1, 2]
eval:
  episodes: 100
  seed: 10000
output:
  dir: runs/experiments/lambda_small
  name: "cc15-attngraph_small-{reward.social}-lam{reward.proxemic.lam}"
figure:
  kind: curves
  x: reward.proxemic.lam     # the lambda of the R_p runs; base (lambda unused) is the flat band
  xlabel: "$\\lambda$"
  reference: {reward.social: base}
  metrics: [SR, CR, TO, MD, SC_0.45, JE]
  title: "R_p weight lambda (100 episodes, mean ± std over 3 seeds, 2e6 steps, AttnGraph small)"
resources:
  num_cpus: 1
  num_gpus: 0
