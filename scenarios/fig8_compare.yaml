# The paper's Fig. 8 rows (scenarios/fig8.yaml) with two controllers on the same pushes. Each row's
# force is found once, by bisection with configs/controllers/paper.yaml running (the paper's measure of
# psi_dot_d, as in fig8.yaml), and both variants are run with that force: `paper` (the paper's
# controller; its rows are fig8.yaml's) and `recovery` (configs/controllers/recovery.yaml). Calibrating
# each variant with its own controller instead gives the recovery controller much larger pushes
# (strong_2: 52.9 N for 0.7 s against 33.2 N). `calibrate: {measure: open_loop, ...}` would match
# psi_dot_d with the controller off instead. The rows must stay those of fig8.yaml (tests/test_campaign.py).
name: fig8_compare
description: The pushes of the paper's Fig. 8 (from behind, standing), calibrated with the paper's controller, for the paper's and the recovery controller.
robot: ../configs/robots/pepper.yaml
controller: ../configs/controllers/paper.yaml
backend: pybullet
duration: 5.0
pushes:
  - {force: [60.0, 0.0, 0.0], height: 0.9, start: 0.2, duration: 0.2, profile: constant}
campaign:
  report: fig8
  open_loop: true             # also psi_dot_d with the controller off
  variants:
    paper: {}
    recovery: {controller: ../configs/controllers/recovery.yaml}
  runs:
    - name: weak_1
      overrides: {pushes: [{force: [60.0, 0.0, 0.0], height: 0.9, start: 0.2, duration: 0.2, profile: constant}]}
      calibrate: {controller: ../configs/controllers/paper.yaml, target: 0.3}
      paper: {psi_dot_d: 0.3, t_d: 0.2, l_r: 0.0, b_dot_max: 0.0, psi_max: 0.06, psi_dot_impact: 0.38}
    - name: weak_2
      overrides: {pushes: [{force: [60.0, 0.0, 0.0], height: 0.9, start: 0.2, duration: 0.4, profile: constant}]}
      calibrate: {controller: ../configs/controllers/paper.yaml, target: 0.44}
      paper: {psi_dot_d: 0.44, t_d: 0.4, l_r: 0.06, b_dot_max: 0.2, psi_max: 0.16, psi_dot_impact: 0.25}
    - name: weak_3
      overrides: {pushes: [{force: [60.0, 0.0, 0.0], height: 0.9, start: 0.2, duration: 0.2, profile: constant}]}
      calibrate: {controller: ../configs/controllers/paper.yaml, target: 0.45}
      paper: {psi_dot_d: 0.45, t_d: 0.2, l_r: 0.0, b_dot_max: 0.0, psi_max: 0.12, psi_dot_impact: 0.42}
    - name: medium_1
      overrides: {pushes: [{force: [60.0, 0.0, 0.0], height: 0.9, start: 0.2, duration: 0.2, profile: constant}]}
      calibrate: {controller: ../configs/controllers/paper.yaml, target: 0.59}
      paper: {psi_dot_d: 0.59, t_d: 0.2, l_r: 0.27, b_dot_max: 0.51, psi_max: 0.2, psi_dot_impact: 0.48}
    - name: medium_2
      overrides: {pushes: [{force: [60.0, 0.0, 0.0], height: 0.9, start: 0.2, duration: 0.4, profile: constant}]}
      calibrate: {controller: ../configs/controllers/paper.yaml, target: 0.6}
      paper: {psi_dot_d: 0.6, t_d: 0.4, l_r: 0.45, b_dot_max: 0.56, psi_max: 0.24, psi_dot_impact: 0.55}
    - name: medium_3
      overrides: {pushes: [{force: [60.0, 0.0, 0.0], height: 0.9, start: 0.2, duration: 0.2, profile: constant}]}
      calibrate: {controller: ../configs/controllers/paper.yaml, target: 0.8}
      paper: {psi_dot_d: 0.8, t_d: 0.2, l_r: 0.32, b_dot_max: 0.77, psi_max: 0.21, psi_dot_impact: 0.8}
    - name: strong_1
      overrides: {pushes: [{force: [60.0, 0.0, 0.0], height: 0.9, start: 0.2, duration: 0.5, profile: constant}]}
      calibrate: {controller: ../configs/controllers/paper.yaml, target: 0.58}
      paper: {psi_dot_d: 0.58, t_d: 0.5, l_r: 0.85, b_dot_max: 1.4, psi_max: 0.28, psi_dot_impact: 0.81}
    - name: strong_2
      overrides: {pushes: [{force: [60.0, 0.0, 0.0], height: 0.9, start: 0.2, duration: 0.7, profile: constant}]}
      calibrate: {controller: ../configs/controllers/paper.yaml, target: 0.61}
      paper: {psi_dot_d: 0.61, t_d: 0.7, l_r: 1.2, b_dot_max: 1.5, psi_max: 0.32, psi_dot_impact: 0.83}
    - name: strong_3
      overrides: {pushes: [{force: [60.0, 0.0, 0.0], height: 0.9, start: 0.2, duration: 0.5, profile: constant}]}
      calibrate: {controller: ../configs/controllers/paper.yaml, target: 0.78}
      paper: {psi_dot_d: 0.78, t_d: 0.5, l_r: 1.0, b_dot_max: 1.8, psi_max: 0.29, psi_dot_impact: 0.8}
