# The paper's weak push (Fig. 5): recovers passively, the base stays still.
name: weak_push
description: Standing still, a weak push from behind on the torso (Fig. 5)
robot: ../configs/robots/pepper.yaml
controller: ../configs/controllers/paper.yaml
backend: pybullet
duration: 2.0
pushes:
  - {force: [60.0, 0.0, 0.0], height: 0.9, start: 0.2, duration: 0.2, profile: half_sine}
