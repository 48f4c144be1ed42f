# The driving cells of scenarios/recovery_map.yaml (9 cells x 2 variants, 0.5 m/s forward before the push;
# most of its time is the 9 F_lim solves, cached in <out>/push_limits/ for reruns).
# Recovery map (issue 11): for every push duration x direction x speed, the largest constant push each
# controller variant recovers (bracket search + bisection on the force), the tilt rate at the end of
# that push measured open loop (the same push with the controller off: wheels hold the pre-push
# velocity, upper body held), the viability limit at that push-end state (toolbox.viability, exact
# two-mass model with the configured limits) and their ratio, the recovery ratio.
#   toolbox run scenarios/recovery_map_driving.yaml [--backend reduced|pybullet] [--workers 2]
# writes reports/recovery_map_driving/report.md (+ .html, .png, results.json, runs/<cell>__<variant>/).
name: recovery_map_driving
description: Recovery map of a robot driving forward at 0.5 m/s (0.05, 0.2 and 0.5 s pushes from behind, the side and the diagonal; paper and recovery controllers side by side).
robot: ../configs/robots/pepper.yaml
controller: ../configs/controllers/paper.yaml
backend: reduced
duration: 4.0                 # s per closed-loop trial: push at 0.2 s, recoveries last up to ~1.5 s
pushes:                       # replaced in every cell (direction, duration, force)
  - {force: [100.0, 0.0, 0.0], height: 0.9, start: 0.2, duration: 0.05, profile: constant}
campaign:
  report: recovery_map
  variants:
    paper: {}                                                     # the paper's controller
    # nonlinear: {controller: ../configs/controllers/paper_nonlinear.yaml}  # paper + nonlinear tilt MPC
    recovery: {controller: ../configs/controllers/recovery.yaml}  # the recovery-oriented controller
  recovery_map:
    durations: [0.05, 0.2, 0.5]             # s
    directions: [behind, side, diagonal]
    speeds: [0.5]                           # m/s forward before the push (initial and reference)
    height: 0.9                             # m
    start: 0.2                              # s
    profile: constant
    peak_window: 0.2                        # s after the push end for the open-loop peak of psi_dot
    search:
      force_min: 5.0                        # N
      force_max: 2000.0                     # N
      impulse_start: 12.0                   # N s: first trial = impulse_start / duration
      growth: 1.5                           # bracket growth per trial
      tolerance: 5.0                        # N: stop when the bracket is at most 5 N ...
      relative_tolerance: 0.02              # ... or 2 % of the force, whichever is smaller
      check_above: 1                        # forces tried above the first failure (non-monotonic check)
