# The paper's Fig. 8: nine pushes from behind. For each row the push force is found by bisection so
# that the tilt rate at the end of the push matches the paper's psi_dot_d for the paper's duration t_d;
# the paper's numbers (from its Fig. 8 table) are carried in 'paper' for the side-by-side report.
# The pushes are constant forces of duration t_d (the paper does not give their profile). With a
# half-sine the force fades while the controller already accelerates the base, so the tilt rate at the
# end of the push is no longer its largest and the same psi_dot_d came with about twice the paper's
# tilt (weak_2: psi_max 0.31 rad against the paper's 0.16; with constant pushes 0.14).
# psi_dot_d is calibrated with the controller running, as the paper measures it; each row also reports
# psi_dot_d open loop (the same push with the controller off). fig8_compare.yaml runs these rows with
# paper.yaml and recovery.yaml on the same pushes (calibrated with paper.yaml).
name: fig8
description: The push-recovery table of the paper's Fig. 8 (pushes from behind, standing still), reproduced.
robot: ../configs/robots/pepper.yaml
controller: ../configs/controllers/paper.yaml
backend: pybullet
duration: 5.0
pushes:
  - {force: [60.0, 0.0, 0.0], height: 0.9, start: 0.2, duration: 0.2, profile: constant}
campaign:
  report: fig8
  open_loop: true             # also psi_dot_d with the controller off (same push for every controller)
  runs:
    - name: weak_1
      overrides: {pushes: [{force: [60.0, 0.0, 0.0], height: 0.9, start: 0.2, duration: 0.2, profile: constant}]}
      calibrate: {target: 0.3}
      paper: {psi_dot_d: 0.3, t_d: 0.2, l_r: 0.0, b_dot_max: 0.0, psi_max: 0.06, psi_dot_impact: 0.38}
    - name: weak_2
      overrides: {pushes: [{force: [60.0, 0.0, 0.0], height: 0.9, start: 0.2, duration: 0.4, profile: constant}]}
      calibrate: {target: 0.44}
      paper: {psi_dot_d: 0.44, t_d: 0.4, l_r: 0.06, b_dot_max: 0.2, psi_max: 0.16, psi_dot_impact: 0.25}
    - name: weak_3
      overrides: {pushes: [{force: [60.0, 0.0, 0.0], height: 0.9, start: 0.2, duration: 0.2, profile: constant}]}
      calibrate: {target: 0.45}
      paper: {psi_dot_d: 0.45, t_d: 0.2, l_r: 0.0, b_dot_max: 0.0, psi_max: 0.12, psi_dot_impact: 0.42}
    - name: medium_1
      overrides: {pushes: [{force: [60.0, 0.0, 0.0], height: 0.9, start: 0.2, duration: 0.2, profile: constant}]}
      calibrate: {target: 0.59}
      paper: {psi_dot_d: 0.59, t_d: 0.2, l_r: 0.27, b_dot_max: 0.51, psi_max: 0.2, psi_dot_impact: 0.48}
    - name: medium_2
      overrides: {pushes: [{force: [60.0, 0.0, 0.0], height: 0.9, start: 0.2, duration: 0.4, profile: constant}]}
      calibrate: {target: 0.6}
      paper: {psi_dot_d: 0.6, t_d: 0.4, l_r: 0.45, b_dot_max: 0.56, psi_max: 0.24, psi_dot_impact: 0.55}
    - name: medium_3
      overrides: {pushes: [{force: [60.0, 0.0, 0.0], height: 0.9, start: 0.2, duration: 0.2, profile: constant}]}
      calibrate: {target: 0.8}
      paper: {psi_dot_d: 0.8, t_d: 0.2, l_r: 0.32, b_dot_max: 0.77, psi_max: 0.21, psi_dot_impact: 0.8}
    - name: strong_1
      overrides: {pushes: [{force: [60.0, 0.0, 0.0], height: 0.9, start: 0.2, duration: 0.5, profile: constant}]}
      calibrate: {target: 0.58}
      paper: {psi_dot_d: 0.58, t_d: 0.5, l_r: 0.85, b_dot_max: 1.4, psi_max: 0.28, psi_dot_impact: 0.81}
    - name: strong_2
      overrides: {pushes: [{force: [60.0, 0.0, 0.0], height: 0.9, start: 0.2, duration: 0.7, profile: constant}]}
      calibrate: {target: 0.61}
      paper: {psi_dot_d: 0.61, t_d: 0.7, l_r: 1.2, b_dot_max: 1.5, psi_max: 0.32, psi_dot_impact: 0.83}
    - name: strong_3
      overrides: {pushes: [{force: [60.0, 0.0, 0.0], height: 0.9, start: 0.2, duration: 0.5, profile: constant}]}
      calibrate: {target: 0.78}
      paper: {psi_dot_d: 0.78, t_d: 0.5, l_r: 1.0, b_dot_max: 1.8, psi_max: 0.29, psi_dot_impact: 0.8}
