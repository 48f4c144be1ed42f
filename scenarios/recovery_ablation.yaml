# What each of recovery.yaml's push-handling options earns (README "Recovery close to the limit"): the
# 0.2 s and 0.5 s pushes from behind, standing, with the options taken away one at a time.
#   toolbox run scenarios/recovery_ablation.yaml [--backend reduced|pybullet] [--workers 2]
# writes reports/recovery_ablation/report.md (~6 min on the reduced plant, 2 cores).
name: recovery_ablation
description: recovery.yaml with and without its push estimate and its supervisor push rules (0.2 and 0.5 s pushes from behind).
robot: ../configs/robots/pepper.yaml
controller: ../configs/controllers/recovery.yaml
backend: reduced
duration: 4.0
pushes:
  - {force: [100.0, 0.0, 0.0], height: 0.9, start: 0.2, duration: 0.2, profile: constant}
campaign:
  report: recovery_map
  run_plots: false
  variants:
    recovery: {}                                                  # as shipped
    no_disturbance:                                               # the MPC plans as if the push had ended
      controller_overrides: {tilt: {disturbance: null}, supervisor: {tilt_exit_push: null}}
    no_push_rules:                                                # the paper's supervisor rules (psi_dot_l 1.5)
      controller_overrides: {supervisor: {psi_dot_direct: 1.5, tilt_push_margin: null, tilt_exit_rate: null}}
    neither:                                                      # recovery.yaml before both
      controller_overrides:
        tilt: {disturbance: null}
        supervisor: {psi_dot_direct: 1.5, tilt_push_margin: null, tilt_exit_rate: null, tilt_exit_push: null}
  recovery_map:
    durations: [0.2, 0.5]                   # s
    directions: [behind]
    speeds: [0.0]                           # m/s
    height: 0.9                             # m
    start: 0.2                              # s
    profile: constant
    peak_window: 0.2                        # s
    search:
      force_min: 5.0                        # N
      force_max: 2000.0                     # N
      impulse_start: 12.0                   # N s
      growth: 1.5
      tolerance: 5.0                        # N
      relative_tolerance: 0.02
      check_above: 1
