# The README's quick start: a small AttnGraph with the proxemic reward on circle crossing with
# 5 humans, trained for a short budget on a laptop CPU (multiprox quickstart sets total_steps).
seed: 0
env:
  scenario: circle_crossing
  num_humans: 5
  num_robots: 1
reward:
  social: proxemic
policy:
  network: attngraph
  preset: small
train:
  # the small preset's training settings (docs/training.md); the paper's are in configs/paper/
  total_steps: 150000
  num_worlds: 32
  rollout_steps: 64
  chunk_len: 16
  lr: 3.0e-4
  clip: 0.2
  epochs: 4
  minibatches: 4
  value_norm: true
  progress_bar: true
  tensorboard: false
eval:
  episodes: 50
