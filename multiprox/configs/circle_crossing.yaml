# multiprox config. Every key maps onto multiprox.config; unknown keys are errors.
seed: 0
env:
  scenario: circle_crossing
  num_humans: 15
  num_robots: 1
  dt: 0.25
  time_limit: 100
  sensing:
    fov_range: 5.0
    fov_angle: 360.0
reward:
  social: proxemic
  collision: -10.0
  success: 10.0
