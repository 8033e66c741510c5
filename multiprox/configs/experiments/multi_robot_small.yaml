# MultiSoc with several robots on the CPU (the paper-preset grid is multi_robot.yaml, for a GPU):
# 1, 2, 3 and 5 robots sharing one MultiSoc `small` policy among 15 humans, circle crossing,
# base vs R_p, the local critic, plus the centralised critic at 3 robots; the CPU settings of
# cpu_repro.yaml, progress weight 2, 2e6 environment (world) steps per run (K robot steps per
# environment step), 3 seeds. Each robot has its own field-of-view R_p. Evaluation:
# per robot-episode rates over the 100 shared episodes (eval seed 10000); collisions split into
# human and robot-robot ones. The 1-robot point is multisoc_single.yaml's MultiSoc runs, whose
# settings are these with env.num_robots = 1 (tests/test_experiment_reuse.py pins it), so it
# is not trained twice: 4 robot settings x 2 rewards x 3 seeds = 24 runs here.
#
#   multiprox sweep configs/experiments/multi_robot_small.yaml --workers 2 --out results/multi_robot_small \
#       --only=-k3-local-
name: multi_robot_small
description: "MultiSoc small with 1, 2, 3, 5 robots (+ centralised critic at 3), base vs R_p, cc15, 2e6 steps"
base:
  env:
    scenario: circle_crossing
    num_humans: 15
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
    snapshot_every: 250
    torch_threads: 1
    update_threads: 1
    numba_threads: 1
    progress_bar: false
    tensorboard: false
grid:
  robots:
    env.num_robots: [2, 3, 5, 3]
    train.critic: [local, local, local, centralised]
  reward.social: [base, proxemic]
seeds: [0, 1, 2]
eval:
  episodes: 100
  seed: 10000
output:
  dir: results/multi_robot_small
  name: "cc15-multisoc_small-k{env.num_robots}-{train.critic}-{reward.social}"
figure:
  kind: table
  title: "MultiSoc small, K robots, circle crossing, 15 humans (100 episodes, per robot-episode, mean ± std over 3 seeds, 2e6 steps)"
resources:
  num_cpus: 1
  num_gpus: 0
