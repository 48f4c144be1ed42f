# The medium push with the supervisor disabled: only the no-tilt MPC of reference [1] (baseline).
name: medium_push_baseline
description: The medium push of Fig. 6 with the baseline controller of reference [1]
robot: ../configs/robots/pepper.yaml
controller: ../configs/controllers/paper.yaml
backend: pybullet
controller_overrides:
  supervisor: {enabled: false}
duration: 3.0
pushes:
  - {force: [100.0, 0.0, 0.0], height: 0.9, start: 0.2, duration: 0.2, profile: half_sine}
