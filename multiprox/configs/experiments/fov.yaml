# Field of view (the paper's field-of-view ablation): SR and MD heatmaps over the FOV aperture x sensing range, with
# R_p (its kernel domain and sigma_r = R_FOV / 1.5 follow the FOV), both networks, circle crossing.
# 2 networks x 4 angles x 4 ranges x 3 seeds = 96 runs.
name: fov
description: "SR and MD heatmaps over env.sensing.fov_angle x env.sensing.fov_range, R_p"
base: ../paper/circle_crossing_{policy.network}_proxemic.yaml
grid:
  network:
    policy.network: [attngraph, multisoc]
  env.sensing.fov_angle: [90, 180, 270, 360]   # degrees, full aperture centred on the heading
  env.sensing.fov_range: [2, 3, 4, 5]          # metres
seeds: [0, 1, 2]
eval:
  episodes: 100
  seed: 10000
output:
  dir: runs/experiments/fov
  name: "{network}-fov{env.sensing.fov_angle}-r{env.sensing.fov_range}"  # -> attngraph-fov90-r2-s0
figure:
  kind: heatmaps
  rows: env.sensing.fov_angle
  cols: env.sensing.fov_range
  facet: network            # one SR/MD figure per network (paper: MultiSoc up, AttnGraph bottom)
resources:
  num_cpus: 2
  num_gpus: auto
