# A short strong push low on the robot (issue 11): the PyBullet base is thrown to psi ~ 0.5 rad and comes
# back down by itself. The paper's supervisor gives up at fallen_angle 0.45 rad: outcome gave_up_standing.
name: low_push
description: Standing still, 250 N half-sine for 0.15 s at 0.4 m height, from behind
robot: ../configs/robots/pepper.yaml
controller: ../configs/controllers/paper.yaml
backend: pybullet
duration: 3.0
pushes:
  - {force: [250.0, 0.0, 0.0], height: 0.4, start: 0.2, duration: 0.15, profile: half_sine}
