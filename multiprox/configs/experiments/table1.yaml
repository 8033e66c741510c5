# Table I of the paper: {circle_crossing, corridor} x {AttnGraph (1 robot),
# MultiSoc (1 robot, as the paper)} x {base, R_d, R_v, R_p} x 3 training seeds = 48 runs, each evaluated on
# the same 100 seeded episodes; mean and std across seeds of every metric.
#
#   multiprox sweep configs/experiments/table1.yaml --dry-run        # list the 48 runs
#   multiprox sweep configs/experiments/table1.yaml --workers 2      # train, evaluate, tabulate
#   multiprox sweep configs/experiments/table1.yaml --backend ray --address auto
name: table1
description: "Table I: both scenarios, both networks, four reward variants, 3 seeds"
# Each run starts from its per-run paper config (configs/paper/); the fields are filled from the
# run's grid values. The grid sets the same keys again, which names the runs.
base: ../paper/{env.scenario}_{policy.network}_{reward.social}.yaml
grid:
  env.scenario: [circle_crossing, corridor]
  network:                          # zip group (names the runs)
    policy.network: [attngraph, multisoc]
  reward.social: [base, distance, velocity, proxemic]
seeds: [0, 1, 2]
eval:
  episodes: 100
  seed: 10000
output:
  dir: runs/experiments/table1
  runs: runs/paper      # run folders, shared with iso_aniso (its R_p runs are these runs)
  name: "{env.scenario}-{network}-{reward.social}"   # -> circle_crossing-attngraph-proxemic-s0
figure:
  kind: table
  title: "Table I: navigation and social metrics (100 episodes, mean ± std over 3 seeds)"
resources:
  num_cpus: 2        # per run (Ray); the trainer's torch threads follow Ray's OMP_NUM_THREADS
  num_gpus: auto     # 1 when train.device is cuda (or auto and the cluster has GPUs), else 0
