# Paper run: circle_crossing x multisoc x base (the paper's hyperparameters).
# multiprox config. Every key maps onto multiprox.config; unknown keys are errors.
seed: 0
env:
  scenario: circle_crossing
  num_humans: 15
  num_robots: 1   # the paper's experiments: one robot among the humans (multi-robot: experiments/multi_robot.yaml)
reward:
  social: base
policy:
  network: multisoc
  preset: paper
train:
  total_steps: 10000000
  num_worlds: 16
  rollout_steps: 128
  lr: 5.0e-05
  gamma: 0.99
  gae_lambda: 0.95
  clip: 0.07
  epochs: 3
  minibatches: 2
  critic: local
eval:
  episodes: 100
