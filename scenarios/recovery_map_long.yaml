# The 0.5 s standing cells of scenarios/recovery_map.yaml (3 directions x 2 variants; ~30 min on the
# reduced plant with --workers 1): where the short-push (open-loop) ratio is not valid and the force
# ratio F*/F_lim is the yardstick. The open-loop ratio's viability solves use 80 intervals (faster,
# slightly lower limits than the default 150).
# Recovery map (issue 11): for every push duration x direction x speed, the largest constant push each
# controller variant recovers (bracket search + bisection on the force), the tilt rate at the end of
# that push measured open loop (the same push with the controller off: wheels hold the pre-push
# velocity, upper body held), the viability limit at that push-end state (toolbox.viability, exact
# two-mass model with the configured limits) and their ratio, the recovery ratio.
#   toolbox run scenarios/recovery_map_long.yaml [--backend reduced|pybullet] [--workers 2]
# writes reports/recovery_map_long/report.md (+ .html, .png, results.json, runs/<cell>__<variant>/).
name: recovery_map_long
description: Long (0.5 s) pushes of the recovery map, paper and recovery controllers side by side.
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
    recovery: {controller: ../configs/controllers/recovery.yaml}  # the recovery-oriented controller
  recovery_map:
    durations: [0.5]                        # s
    directions: [behind, side, diagonal]    # pushing forward, to the left, forward-left (base frame)
    speeds: [0.0]                           # m/s forward before the push (initial and reference)
    height: 0.9                             # m
    start: 0.2                              # s
    profile: constant
    viability_intervals: 80                 # shooting intervals of the open-loop ratio's limit
    peak_window: 0.2                        # s after the push end for the open-loop peak of psi_dot
    search:
      force_min: 5.0                        # N
      force_max: 2000.0                     # N
      impulse_start: 12.0                   # N s: first trial = impulse_start / duration
      growth: 1.5                           # bracket growth per trial
      tolerance: 5.0                        # N: stop when the bracket is at most 5 N ...
      relative_tolerance: 0.02              # ... or 2 % of the force, whichever is smaller
      check_above: 1                        # forces tried above the first failure (non-monotonic check)
