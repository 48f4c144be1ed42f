# Driving forward at 0.3 m/s, pushed from behind.
name: driving_push
description: Driving at 0.3 m/s, a medium push from behind
robot: ../configs/robots/pepper.yaml
controller: ../configs/controllers/paper.yaml
backend: pybullet
duration: 3.0
initial: {base_velocity: [0.3, 0.0], yaw: 0.0}
reference: {base_velocity: [0.3, 0.0], yaw_rate: 0.0}
pushes:
  - {force: [100.0, 0.0, 0.0], height: 0.9, start: 0.5, duration: 0.2, profile: half_sine}
