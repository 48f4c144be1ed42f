# The paper's medium push (Fig. 6): tilt MPC, then landing, then back to no tilt.
name: medium_push
description: Standing still, a medium push from behind on the torso (Fig. 6)
robot: ../configs/robots/pepper.yaml
controller: ../configs/controllers/paper.yaml
backend: pybullet
duration: 3.0
pushes:
  - {force: [100.0, 0.0, 0.0], height: 0.9, start: 0.2, duration: 0.2, profile: half_sine}
