# low_push with the supervisor's region criterion: fallen only when (psi, psi_dot) stays outside the
# recoverable region: the shipped toolbox viability regions (configs/viability/pepper_<axis>.json), the
# closed-form actuated outer bound of toolbox.control.recovery_bound about an axis without one.
name: low_push_region
description: low_push, supervisor fallen_criterion region
robot: ../configs/robots/pepper.yaml
controller: ../configs/controllers/paper.yaml
controller_overrides:
  supervisor:
    fallen_criterion: region
    fallen_region:
      front: configs/viability/pepper_front.json
      left: configs/viability/pepper_left.json
      right: configs/viability/pepper_right.json
backend: pybullet
duration: 3.0
pushes:
  - {force: [250.0, 0.0, 0.0], height: 0.4, start: 0.2, duration: 0.15, profile: half_sine}
