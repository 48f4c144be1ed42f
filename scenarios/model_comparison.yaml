# Which tilt model is good enough, where, at what cost: the same grid of pushes from behind (plus a
# side push) with the linear tilt MPC, the nonlinear one, and the baseline controller of [1] (no tilt
# MPC). `toolbox run scenarios/model_comparison.yaml` makes the closed-loop comparison;
# `toolbox compare scenarios/model_comparison.yaml` the open-loop one (linear vs exact model against
# the rigid-body robot).
name: model_comparison
description: A grid of pushes (force x duration, from behind and from the side) run with three controllers.
robot: ../configs/robots/pepper.yaml
controller: ../configs/controllers/paper.yaml
backend: pybullet
duration: 3.0
pushes:
  - {force: [100.0, 0.0, 0.0], height: 0.9, start: 0.2, duration: 0.2, profile: half_sine}
campaign:
  report: comparison
  grid:
    pushes.0.force: [[60.0, 0.0, 0.0], [90.0, 0.0, 0.0], [120.0, 0.0, 0.0], [150.0, 0.0, 0.0], [0.0, 100.0, 0.0]]
    pushes.0.duration: [0.2, 0.4]
  variants:
    linear: {}
    nonlinear: {controller_overrides: {tilt: {model: nonlinear}}}
    baseline: {controller_overrides: {supervisor: {enabled: false}}}
