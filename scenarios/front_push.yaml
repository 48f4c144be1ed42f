# A push from the front, slightly from the left: the robot tilts backward about its right edge.
name: front_push
description: Standing still, pushed from the front-left toward the back wheel
robot: ../configs/robots/pepper.yaml
controller: ../configs/controllers/paper.yaml
backend: pybullet
duration: 3.0
pushes:
  - {force: [-110.0, -60.0, 0.0], height: 0.9, start: 0.2, duration: 0.2, profile: half_sine}
