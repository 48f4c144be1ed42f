# Robustness of the paper's controller on the rigid-body robot: random pushes from every direction up to
# about its recovery limit, with late commands and biased IMUs (the estimator's), standing or driving.
# Replay one run alone: toolbox run scenarios/robustness_pybullet.yaml --only random_0042__mismatch.
# The mass and CoM-height overrides scale and lift every link of the upper body of the URDF's link table;
# the wheel-position overrides (±1 cm per coordinate) move each wheel joint of the URDF horizontally.
name: robustness_pybullet
description: Random pushes (all directions, 0.2 s, up to about the paper controller's limit) on PyBullet with upper-body mass ±20 %, CoM height ±2 cm, wheel positions ±1 cm, 0-2 periods of delay, slopes up to 5° and IMU biases (gyro up to 0.02 rad/s, accelerometer up to 0.1 m/s²), standing or driving up to 0.5 m/s.
robot: ../configs/robots/pepper.yaml
controller: ../configs/controllers/paper.yaml
backend: pybullet
duration: 3.0
pushes:
  - {force: [60.0, 0.0, 0.0], height: 0.9, start: 0.3, duration: 0.2, profile: constant}
campaign:
  report: robustness
  run_plots: false
  random:
    runs: 100
    seed: 2027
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
      plant.pybullet.estimator.imu_noise.gyro_bias: {polar: {magnitude: {uniform: [0.0, 0.02]}, angle_deg: {uniform: [0.0, 360.0]}}}
      plant.pybullet.estimator.imu_noise.accel_bias: {polar: {magnitude: {uniform: [0.0, 0.1]}, angle_deg: {uniform: [0.0, 360.0]}}}
