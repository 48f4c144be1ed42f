# Pepper (Aldebaran/SoftBank), parameters of the reduced models of equations (1)-(7).
# Sources: [URDF] the public Apache-2.0 URDF (ros-naoqi/pepper_robot), forward kinematics in the
# standing posture "StandInit"; [WG] Aldebaran's public mpc-walkgen defaults; [P] the ICRA 2015 paper.
# Frames: base frame x forward, y left, z up, origin at the ground projection of the base CoM b.
# The values below are the forward kinematics of the link table (configs/robots/pepper_links.yaml)
# in StandInit, rounded; tests/test_kinematics.py checks them against it. The URDF's Tibia frame is
# 2.5 mm behind the base CoM, so wheel positions and d are measured from the CoM, not from Tibia.
name: pepper
gravity: 9.81                 # m/s^2
base:                         # mobile base = link Tibia + three wheels
  mass: 16.342                # m_b, kg [URDF FK], high confidence
  com_height: 0.1256          # l, m [URDF FK], high ([WG] used 0.13)
upper_body:                   # every other link
  mass: 12.339                # m_c, kg [URDF FK], high confidence
  com_height: 0.7628          # h, m [URDF FK, StandInit] (0.797 with all joints at zero; [WG] 0.73-0.76)
wheels:
  radius: 0.07                # m, axle height [URDF], medium confidence
  positions:                  # ground contact points (x, y), m [URDF]
    front_left: [0.0875, 0.155]
    front_right: [0.0875, -0.155]
    back: [-0.1725, 0.0]
support_margin: 0.01          # m, safety margin of the CoP constraint (shrinks the triangle)
tilt_axes:                    # edges of the support triangle; d = distance to the base centre (6)
  front: {wheels: [front_left, front_right], d: 0.0875}  # derived from the wheel positions
  left: {wheels: [back, front_left], d: 0.0884}          # tilting to the robot's left
  right: {wheels: [front_right, back], d: 0.0884}        # tilting to the robot's right
limits:
  base_velocity: 2.0          # m/s per axis; the paper's robot reached 1.8 m/s in recoveries [P Fig. 8]
  base_acceleration: 4.0      # m/s^2 per axis [WG tests]
  base_jerk: null             # no bound on the base jerk ([WG] tests used 160 m/s^3)
  upper_body_reach: [0.10, 0.06]  # m, |c - b| box in the base frame: hip roll limits give +-0.060 m
                                  # sideways; hip pitch ~+-0.14 m forward, kept at 0.10
