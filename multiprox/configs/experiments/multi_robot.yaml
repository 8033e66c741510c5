# Multi-robot MultiSoc (beyond the paper, whose experiments have one robot): success and social
# metrics versus the number of robots sharing one MultiSoc policy, base vs R_p, circle crossing
# with 15 humans. 4 robot counts x 2 rewards x 3 seeds = 24 runs. Every robot of a world is one
# sample of the shared policy; evaluation reports per-robot means over the shared episode set.
#
#   multiprox sweep configs/experiments/multi_robot.yaml --dry-run
#   multiprox sweep configs/experiments/multi_robot.yaml --workers 2
name: multi_robot
description: "MultiSoc with 1, 2, 3, 5 robots, base vs R_p, circle crossing, 15 humans"
base: ../paper/circle_crossing_multisoc_{reward.social}.yaml
grid:
  env.num_robots: [1, 2, 3, 5]
  reward.social: [base, proxemic]
seeds: [0, 1, 2]
eval:
  episodes: 100
  seed: 10000
output:
  dir: runs/experiments/multi_robot
  name: "multisoc-{reward.social}-k{env.num_robots}"   # -> multisoc-proxemic-k3-s0
figure:
  kind: curves
  x: env.num_robots
  xlabel: "number of robots $K$"
  series: reward.social
resources:
  num_cpus: 2
  num_gpus: auto
