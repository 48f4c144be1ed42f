# The paper's strong push (Fig. 7): a gradual push over 0.6 s, beyond what the base can recover.
name: strong_push
description: Standing still, pushed gradually from behind for 0.6 s (Fig. 7)
robot: ../configs/robots/pepper.yaml
controller: ../configs/controllers/paper.yaml
backend: pybullet
duration: 3.0
pushes:
  - {force: [120.0, 0.0, 0.0], height: 0.9, start: 0.2, duration: 0.6, profile: ramp}
