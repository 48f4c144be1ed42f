# Robustness of the paper's controller: random pushes from every direction up to about its recovery
# limit, on a plant that is not the controller's model, with late commands and biased IMUs, standing or
# driving. Each run is drawn from the seed (replay one alone: toolbox run scenarios/robustness.yaml
# --only random_0042__mismatch); paired_nominal runs every draw also on the nominal plant, so the report
# compares the same pushes with and without mismatch.
#   Reduced plant (500 draws × 2 = 1000 runs):  toolbox run scenarios/robustness.yaml
#   PyBullet: scenarios/robustness_pybullet.yaml (100 draws × 2; upper-body mass, CoM height and
#   wheel positions overridden the same way)
# Wheel positions move by up to ±1 cm per coordinate; the plant's edge distances d follow from them.
name: robustness
description: Random pushes (all directions, 0.2 s, up to about the paper controller's limit) on a mismatched reduced plant (upper-body mass ±20 %, CoM height ±2 cm, wheel positions ±1 cm, 0-2 periods of delay, slopes up to 5°), standing or driving up to 0.5 m/s.
robot: ../configs/robots/pepper.yaml
controller: ../configs/controllers/paper.yaml
backend: reduced
duration: 3.0
pushes:
  - {force: [60.0, 0.0, 0.0], height: 0.9, start: 0.3, duration: 0.2, profile: constant}
campaign:
  report: robustness
  run_plots: false
  random:
    runs: 500
    seed: 2026
    paired_nominal: true
    sample:
      pushes.0.force: {polar: {magnitude: {uniform: [20.0, 90.0]}, angle_deg: {uniform: [0.0, 360.0]}}}
      pushes.0.height: {uniform: [0.6, 1.0]}
      initial.base_velocity: {polar: {magnitude: {uniform: [0.0, 0.5]}, angle_deg: {uniform: [0.0, 360.0]}, z: null}}
      plant.robot_overrides.upper_body.mass: {uniform: [9.871, 14.807]}         # 12.339 kg ± 20 %
      plant.robot_overrides.upper_body.com_height: {uniform: [0.7428, 0.7828]}  # 0.7628 m ± 2 cm
      plant.robot_overrides.wheels.positions.front_left: {vector: [{uniform: [0.0775, 0.0975]}, {uniform: [0.145, 0.165]}]}
      plant.robot_overrides.wheels.positions.front_right: {vector: [{uniform: [0.0775, 0.0975]}, {uniform: [-0.165, -0.145]}]}
      plant.robot_overrides.wheels.positions.back: {vector: [{uniform: [-0.1825, -0.1625]}, {uniform: [-0.01, 0.01]}]}
      plant.control_delay: {integer: [0, 2]}
      plant.slope.angle_deg: {uniform: [0.0, 5.0]}
      plant.slope.direction_deg: {uniform: [0.0, 360.0]}
