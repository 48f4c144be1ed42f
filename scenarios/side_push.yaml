# A push from the robot's right side (force toward +y): it tilts about its left edge.
name: side_push
description: Standing still, pushed from the right side toward +y
robot: ../configs/robots/pepper.yaml
controller: ../configs/controllers/paper.yaml
backend: pybullet
duration: 3.0
pushes:
  - {force: [0.0, 80.0, 0.0], height: 0.9, start: 0.2, duration: 0.2, profile: half_sine}
