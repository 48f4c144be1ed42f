# The recovery controller: paper.yaml with the wheels' velocity lag compensated in the command, the tilt
# plan's first-sample acceleration applied at once, a finer sampling of the same 1.6 s horizon, the push
# estimated and predicted by the tilt MPC, and a detected tilt going to the tilt MPC at once
# (README "Recovery close to the limit" for the measurements).
horizon: 20                   # N samples: 1.6 s horizon as the paper's, sampled finer
sampling_period: 0.08         # T, s: the base reaches the planned acceleration 20 % sooner than at 0.1 s
resolve_period: 0.02          # s: the robot's motion loop runs at 50 Hz [WG]
no_tilt:                      # reference [1]; [WG] late-2013 weights, but for the velocity
  weights:
    base_velocity: 10.0       # paper.yaml 100 brakes at the CoP limit after a recovery, which the rigid
                              # body does not hold (PyBullet Fig. 8 strong_3: re-tilts while braking from
                              # 1.8 m/s, rocking at 5 s); 10: 9/9 Fig. 8 rows on PyBullet instead of 8/9,
                              # the same F* in all 9 standing cells of the reduced-plant map, 0.5 m/s
                              # reached as fast, the weak push still never tilts
    base_position: 0.0
    cop_centring: 10.0
    upper_body_centring: 100.0
    jerk: 1.0e-5
tilt:                         # objective (22)-(24): w1, w2, w3 (not published in the paper)
  weights:                    # w1 = 100 (mpc-walkgen's 10 held the robot tilted for > 1.5 s, driving 5 m
    tilt_angle: 100.0         # at the speed limit in the Fig. 8 medium rows; 100 lands in 0.4-0.7 s)
    tilt_rate: 10.0
    jerk: 1.0e-3
  upper_body_reach_toward_tilt: 0.0  # m: as paper.yaml (0.01: hard tilt QP feasible on 98.6 % of random
                                     # falling states instead of 94.4 %, but ratio 0.894 not 0.905)
  upper_body_acceleration_limit: 10.0  # m/s^2, |c_ddot - b_ddot| along the tilt (hard, also in the soft
                                     # fallback). Recoveries on the reduced plant use < 2. Without it a soft
                                     # tilt QP of a falling-back state planned 1e3-1e6 m/s^3 upper-body jerks
                                     # (PyBullet: 1e3-3e4 m/s commands in most falls); 7-force grids of 5
                                     # PyBullet cells: 19 of 35 pushes recovered instead of 13 (paper 12)
  upper_body_reach_cap_delay: 1      # samples: the cap above from the 2nd sample on, the robot's reach at
                                     # the 1st. A state leaning 3-5 cm towards the tilt cannot be back at 0
                                     # within T (it needs jerks ~1e14 m/s^3): with 0 the hard tilt QP is
                                     # infeasible there (8 of 143 random falling states), with 1 never;
                                     # the largest recovered push is the same (389 N)
  disturbance:                       # the push estimated (residual of (7) at the measured state) and
    hold: 0.2                        # predicted over the next 0.2 s (toolbox.control.disturbance); with
                                     # null the MPC plans as if the push had ended. Recovery map, reduced
                                     # plant, from behind: 0.5 s push 60.8 -> 75.1 N, 0.2 s 119.5 -> 125.2 N
                                     # (hold 0.4 and measured accelerations the same; hold 0.1: 73.4 N)
landing:                      # section V-A: tracking weights at zero
  weights:
    cop_centring: 10.0
    upper_body_centring: 100.0
    jerk: 1.0e-5
supervisor:                   # Fig. 4
  enabled: true
  psi_dot_direct: 0.4         # psi_dot_l, rad/s: above the weak push's 0.36 rad/s (it never enters tilt)
  tilt_exit_rate: 0.1         # rad/s: tilt hands over to landing only once psi_dot <= 0.1 (a long push
                              # may still act: with psi_dot_l the robot landed mid-push, 0.5 s 67.5 N;
                              # with 0.15 the diagonal 0.5 s push at 103 N went on landing and fell;
                              # with 0.05, on PyBullet, a 140 N 0.05 s push kept it in tilt until it fell)
  tilt_exit_push: 2.0         # kg m: and not while the push estimate (tilt.disturbance) is below -2, i.e.
                              # a tipping push of > 22 N at 0.9 m still acts. Driving at 0.5 m/s, 0.5 s
                              # from behind: the base held psi_dot < 0.1 against a 70 N push, landing
                              # (0.38-0.52 s) let it tip again and it fell; with it 70 N recovered
  tilt_push_margin: 7.5       # rad/s^2: a detected tilt with psi_ddot > passive + 7.5 goes to tilt at
                              # once (reduced plant: the weak push peaks at 7.1, a 0.5 s push near the
                              # limit shows 8.8). Detected tilts going to landing first hold the base
                              # for 0.04-0.06 s of the push: 0.2 s 109.7 -> 125.2 N, 0.5 s 65 -> 75.1 N
  psi_dot_impact_limit: 0.8   # psi_dot_lim, rad/s [P section VII]
  tilt_detection_angle: 0.01  # rad
  tilt_detection_rate: 0.15   # rad/s
  landed_angle: 0.005         # rad
  settle_time: 0.1            # s on three wheels before leaving landing
  fallen_angle: 0.45          # rad: beyond any recoverable tilt of Pepper (paper max 0.32)
  external_force_margin: null  # paper.yaml's 2.0 rad/s^2 holds the no-tilt MPC (which brakes the base
                               # towards zero velocity) while psi_ddot shows a push and the landing looks
                               # safe; null goes to landing at once. Fig. 8 rows on PyBullet at the paper
                               # controller's forces (fig8_compare.yaml): 9/9 instead of 8/9 (strong_2)
  impact_estimator: exact_rotation  # energy of the exact rotation (3); "paper" = (28)-(31)
command:                      # toolbox.control.lag; the reduced plant's wheel loop has tau_b 0.02 s
  base_velocity_time_constant: 0.02  # s: the base command inverts the wheels' first-order velocity loop
  tilt_acceleration: first_sample    # the tilt plan's acceleration at t + T applied at once
solver:
  backend: daqp               # daqp | clarabel | qpoases
  primal_tolerance: 1.0e-9
  dual_tolerance: 1.0e-12
  max_iterations: 1000
  feasibility_check: 1.0e-6
  soft_constraint_weight: 1.0e6
  max_condition_number: 1.0e9
