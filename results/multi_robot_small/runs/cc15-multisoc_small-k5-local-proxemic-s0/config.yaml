seed: 0
env:
  scenario: circle_crossing
  human_model: orca
  num_humans: 15
  num_robots: 5
  dt: 0.25
  time_limit: 100
  spawn_gap: 0.25
  keep_finished: false
  humans:
    radius: 0.3
    v_pref: 1.0
    randomize_attributes: false
    v_pref_range:
    - 0.5
    - 1.5
    radius_range:
    - 0.3
    - 0.5
    social_force_fraction: 0.5
    random_goal_change:
      enabled: false
      probability: 0.5
      period: 5.0
  robots:
    radius: 0.3
    v_pref: 1.0
    visible_to_humans: false
    heading_speed_threshold: 0.05
  orca:
    neighbor_dist: 10.0
    max_neighbors: -1
    time_horizon: 5.0
    time_horizon_obst: 5.0
    safety_space: 0.15
    radius_pad: 0.01
  social_force:
    A: 2.0
    B: 1.0
    KI: 1.0
    wall_A: 2.0
    wall_B: 0.2
  sensing:
    fov_range: 5.0
    fov_angle: 360.0
    robot_range: null
  observation:
    frame: heading
  circle_crossing:
    circle_radius: 8.485281374238571
    position_noise: 0.5
    robot_square: 6.0
    min_start_goal: 8.0
  corridor:
    width: 8.5
    length: 17.0
    wall_thickness: 0.5
    band: 5.0
reward:
  social: proxemic
  collision: -10.0
  success: 10.0
  potential_weight: 2.0
  proxemic:
    lam: 15.0
    resolution: 0.1
    kernel_sigma: null
    zones:
      intimate:
      - 0.0
      - 0.2
      - 0.5
      personal:
      - 0.45
      - 0.3
      - 0.3
      social:
      - 1.0
      - 0.5
      - 0.15
      public:
      - 2.6
      - 0.9
      - 0.05
    aniso_speed_threshold: 0.05
    aniso_front_gain: 1.0
    difference: state
  distance:
    d_disc: 0.25
    k_d: 2.5
  velocity:
    d_p: 1.2
    k_v: 0.5
policy:
  network: multisoc
  preset: small
  sizes: {}
  log_std_init: -0.5
train:
  total_steps: 2000000
  num_worlds: 32
  rollout_steps: 64
  lr: 0.0003
  gamma: 0.99
  gae_lambda: 0.95
  clip: 0.2
  epochs: 4
  minibatches: 4
  chunk_len: 16
  value_coef: 0.5
  clip_value_loss: false
  entropy_coef: 0.0
  max_grad_norm: 0.5
  critic: local
  value_norm: true
  anneal_lr: false
  target_kl: null
  device: cpu
  torch_threads: 1
  update_threads: 1
  numba_threads: 1
  checkpoint_every: 50
  snapshot_every: 250
  log_every: 1
  tensorboard: false
  progress_bar: false
eval:
  episodes: 100
  seed: 10000
  deterministic: true
  ttc_horizon: 3.0
