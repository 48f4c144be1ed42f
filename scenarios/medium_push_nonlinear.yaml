# The paper's medium push (Fig. 6) with the nonlinear tilt MPC: exact rotation (3), heights changing
# with psi, solved by SQP (real-time iteration, toolbox/mpc/tilt_nonlinear.py); everything else as
# medium_push.yaml.
name: medium_push_nonlinear
description: Standing still, a medium push from behind on the torso (Fig. 6), nonlinear tilt MPC
robot: ../configs/robots/pepper.yaml
controller: ../configs/controllers/paper.yaml
backend: reduced
controller_overrides:
  tilt: {model: nonlinear}
duration: 3.0
pushes:
  - {force: [100.0, 0.0, 0.0], height: 0.9, start: 0.2, duration: 0.2, profile: half_sine}
