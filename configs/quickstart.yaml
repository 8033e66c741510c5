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
  total_steps: 30000
  num_worlds: 16
  rollout_steps: 64
  chunk_len: 16
  lr: 3.0e-4
  epochs: 3
  minibatches: 2
  clip: 0.1
  progress_bar: true
  tensorboard: false
eval:
  episodes: 50
