# Link table of Pepper: masses, CoMs, inertias, joint origins, axes and limits, as numbers.
# Copied verbatim (keys source ... imu_frames) from the project's reference material; its source and
# licence line is the `source:` entry below (the public Apache-2.0 URDF of ros-naoqi/pepper_robot).
# The sections after `imu_frames` (mobile_base, postures) are the toolbox's additions, not in the URDF.
# Read by toolbox.model.kinematics.load_link_table (the toolbox never reads the reference material at run time).
source: ros-naoqi/pepper_robot, pepper_description/urdf/pepper1.0_generated_urdf/pepper.urdf (commit 60d4e08, Apache-2.0).
  Numbers only; the tree is rooted at base_link/torso as in the source, so a wheeled simulation must re-root it at Tibia (the
  mobile base).
units: SI (m, kg, kg*m^2, rad, N*m, rad/s); com_* and inertia are in each link's own frame
links:
  Neck:
    mass: 0.27391
    com_xyz: [-0.00207, 0.0, -0.02636]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 0.000343501, ixy: 0.0, ixz: -1.88563e-05, iyy: 0.000493898, iyz: 2.09863e-06, izz: 0.000215252}
  Head:
    mass: 1.51893
    com_xyz: [0.00312, 0.0, 0.11152]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 0.00597209, ixy: 0.0, ixz: 0.000125138, iyy: 0.0059054, iyz: 4.3428e-07, izz: 0.00570374}
  Hip:
    mass: 1.02338
    com_xyz: [0.00032, 0.0, -0.06039]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 0.00502422, ixy: 0.0, ixz: -2.54911e-05, iyy: 0.00640971, iyz: 0.000159449, izz: 0.00441082}
  Pelvis:
    mass: 2.45917
    com_xyz: [0.00237, 0.0, -0.09654]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 0.034351, ixy: 0.0, ixz: 0.000223034, iyy: 0.0303122, iyz: -8.37542e-05, izz: 0.0143771}
  Tibia:
    mass: 11.6015
    com_xyz: [0.00220451, 0.0, -0.185729]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 0.129229, ixy: -0.000401943, ixz: 0.00048556, iyy: 0.122839, iyz: -1.01666e-08, izz: 0.108168}
  torso:
    mass: 3.99533
    com_xyz: [0.00322, 0.0, -0.01029]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 0.0452761, ixy: 0.0, ixz: 0.00499091, iyy: 0.0432702, iyz: -0.000266886, izz: 0.0258881}
  LShoulder:
    mass: 0.3125
    com_xyz: [0.00018, -0.01856, 0.00099]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 0.000361198, ixy: -1.98347e-06, ixz: 6.35907e-07, iyy: 0.000137229, iyz: -5.68878e-06, izz: 0.000399194}
  LBicep:
    mass: 0.50527
    com_xyz: [0.08151, 0.01284, -0.01017]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 0.000500872, ixy: -3.55918e-05, ixz: 8.51263e-05, iyy: 0.00126284, iyz: 9.06813e-06, izz: 0.00115718}
  LElbow:
    mass: 0.27495
    com_xyz: [-0.02297, -0.00019, 0.00119]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 0.000122971, ixy: 9.86024e-07, ixz: -2.55838e-05, iyy: 0.000331766, iyz: -1.98925e-06, izz: 0.000303047}
  LForeArm:
    mass: 0.16579
    com_xyz: [0.0593, 0.00271, -0.01014]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 0.00156513, ixy: 1.47517e-05, ixz: -6.05746e-05, iyy: 0.00173219, iyz: -1.7619e-07, izz: 0.000273081}
  l_wrist:
    mass: 0.27555
    com_xyz: [0.03536, -0.00072, -0.00207]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 0.000151643, ixy: 1.06629e-05, ixz: 2.89509e-06, iyy: 0.000431099, iyz: -3.13715e-06, izz: 0.000456172}
  l_gripper:
    mass: 2.0e-06
    com_xyz: [0.0, 0.0, 0.0]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 1.1e-09, ixy: 0.0, ixz: 0.0, iyy: 1.1e-09, iyz: 0.0, izz: 1.1e-09}
  RShoulder:
    mass: 0.3125
    com_xyz: [0.00018, 0.01856, 0.00099]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 0.000361198, ixy: 1.98347e-06, ixz: 6.35907e-07, iyy: 0.000137229, iyz: 5.68878e-06, izz: 0.000399194}
  RBicep:
    mass: 0.50527
    com_xyz: [0.08151, -0.01284, -0.01017]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 0.000500872, ixy: 3.55918e-05, ixz: 8.51263e-05, iyy: 0.00126284, iyz: -9.06813e-06, izz: 0.00115718}
  RElbow:
    mass: 0.27495
    com_xyz: [-0.02297, 0.00019, 0.00119]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 0.000122971, ixy: -9.86024e-07, ixz: -2.55838e-05, iyy: 0.000331766, iyz: 1.98925e-06, izz: 0.000303047}
  RForeArm:
    mass: 0.16579
    com_xyz: [0.0593, -0.00271, -0.01014]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 0.00156513, ixy: -1.47517e-05, ixz: -6.05746e-05, iyy: 0.00173219, iyz: 1.7619e-07, izz: 0.000273081}
  r_wrist:
    mass: 0.27555
    com_xyz: [0.03536, 0.00072, -0.00207]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 0.000151643, ixy: -1.06629e-05, ixz: 2.89509e-06, iyy: 0.000431099, iyz: 3.13715e-06, izz: 0.000456172}
  r_gripper:
    mass: 2.0e-06
    com_xyz: [0.0, 0.0, 0.0]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 1.1e-09, ixy: 0.0, ixz: 0.0, iyy: 1.1e-09, iyz: 0.0, izz: 1.1e-09}
  RFinger41_link:
    mass: 2.0e-06
    com_xyz: [0.0, 0.0, 0.0]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 1.1e-09, ixy: 0.0, ixz: 0.0, iyy: 1.1e-09, iyz: 0.0, izz: 1.1e-09}
  LFinger42_link:
    mass: 2.0e-06
    com_xyz: [0.0, 0.0, 0.0]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 1.1e-09, ixy: 0.0, ixz: 0.0, iyy: 1.1e-09, iyz: 0.0, izz: 1.1e-09}
  RFinger12_link:
    mass: 2.0e-06
    com_xyz: [0.0, 0.0, 0.0]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 1.1e-09, ixy: 0.0, ixz: 0.0, iyy: 1.1e-09, iyz: 0.0, izz: 1.1e-09}
  LFinger33_link:
    mass: 2.0e-06
    com_xyz: [0.0, 0.0, 0.0]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 1.1e-09, ixy: 0.0, ixz: 0.0, iyy: 1.1e-09, iyz: 0.0, izz: 1.1e-09}
  RFinger31_link:
    mass: 2.0e-06
    com_xyz: [0.0, 0.0, 0.0]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 1.1e-09, ixy: 0.0, ixz: 0.0, iyy: 1.1e-09, iyz: 0.0, izz: 1.1e-09}
  LFinger21_link:
    mass: 2.0e-06
    com_xyz: [0.0, 0.0, 0.0]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 1.1e-09, ixy: 0.0, ixz: 0.0, iyy: 1.1e-09, iyz: 0.0, izz: 1.1e-09}
  RFinger32_link:
    mass: 2.0e-06
    com_xyz: [0.0, 0.0, 0.0]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 1.1e-09, ixy: 0.0, ixz: 0.0, iyy: 1.1e-09, iyz: 0.0, izz: 1.1e-09}
  LFinger13_link:
    mass: 2.0e-06
    com_xyz: [0.0, 0.0, 0.0]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 1.1e-09, ixy: 0.0, ixz: 0.0, iyy: 1.1e-09, iyz: 0.0, izz: 1.1e-09}
  LFinger32_link:
    mass: 2.0e-06
    com_xyz: [0.0, 0.0, 0.0]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 1.1e-09, ixy: 0.0, ixz: 0.0, iyy: 1.1e-09, iyz: 0.0, izz: 1.1e-09}
  LFinger11_link:
    mass: 2.0e-06
    com_xyz: [0.0, 0.0, 0.0]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 1.1e-09, ixy: 0.0, ixz: 0.0, iyy: 1.1e-09, iyz: 0.0, izz: 1.1e-09}
  RFinger22_link:
    mass: 2.0e-06
    com_xyz: [0.0, 0.0, 0.0]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 1.1e-09, ixy: 0.0, ixz: 0.0, iyy: 1.1e-09, iyz: 0.0, izz: 1.1e-09}
  RFinger13_link:
    mass: 2.0e-06
    com_xyz: [0.0, 0.0, 0.0]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 1.1e-09, ixy: 0.0, ixz: 0.0, iyy: 1.1e-09, iyz: 0.0, izz: 1.1e-09}
  LFinger22_link:
    mass: 2.0e-06
    com_xyz: [0.0, 0.0, 0.0]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 1.1e-09, ixy: 0.0, ixz: 0.0, iyy: 1.1e-09, iyz: 0.0, izz: 1.1e-09}
  RFinger21_link:
    mass: 2.0e-06
    com_xyz: [0.0, 0.0, 0.0]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 1.1e-09, ixy: 0.0, ixz: 0.0, iyy: 1.1e-09, iyz: 0.0, izz: 1.1e-09}
  LFinger41_link:
    mass: 2.0e-06
    com_xyz: [0.0, 0.0, 0.0]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 1.1e-09, ixy: 0.0, ixz: 0.0, iyy: 1.1e-09, iyz: 0.0, izz: 1.1e-09}
  LFinger12_link:
    mass: 2.0e-06
    com_xyz: [0.0, 0.0, 0.0]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 1.1e-09, ixy: 0.0, ixz: 0.0, iyy: 1.1e-09, iyz: 0.0, izz: 1.1e-09}
  RFinger23_link:
    mass: 2.0e-06
    com_xyz: [0.0, 0.0, 0.0]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 1.1e-09, ixy: 0.0, ixz: 0.0, iyy: 1.1e-09, iyz: 0.0, izz: 1.1e-09}
  RFinger11_link:
    mass: 2.0e-06
    com_xyz: [0.0, 0.0, 0.0]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 1.1e-09, ixy: 0.0, ixz: 0.0, iyy: 1.1e-09, iyz: 0.0, izz: 1.1e-09}
  LFinger23_link:
    mass: 2.0e-06
    com_xyz: [0.0, 0.0, 0.0]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 1.1e-09, ixy: 0.0, ixz: 0.0, iyy: 1.1e-09, iyz: 0.0, izz: 1.1e-09}
  LFinger43_link:
    mass: 2.0e-06
    com_xyz: [0.0, 0.0, 0.0]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 1.1e-09, ixy: 0.0, ixz: 0.0, iyy: 1.1e-09, iyz: 0.0, izz: 1.1e-09}
  RFinger43_link:
    mass: 2.0e-06
    com_xyz: [0.0, 0.0, 0.0]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 1.1e-09, ixy: 0.0, ixz: 0.0, iyy: 1.1e-09, iyz: 0.0, izz: 1.1e-09}
  RFinger42_link:
    mass: 2.0e-06
    com_xyz: [0.0, 0.0, 0.0]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 1.1e-09, ixy: 0.0, ixz: 0.0, iyy: 1.1e-09, iyz: 0.0, izz: 1.1e-09}
  LFinger31_link:
    mass: 2.0e-06
    com_xyz: [0.0, 0.0, 0.0]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 1.1e-09, ixy: 0.0, ixz: 0.0, iyy: 1.1e-09, iyz: 0.0, izz: 1.1e-09}
  RFinger33_link:
    mass: 2.0e-06
    com_xyz: [0.0, 0.0, 0.0]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 1.1e-09, ixy: 0.0, ixz: 0.0, iyy: 1.1e-09, iyz: 0.0, izz: 1.1e-09}
  LThumb1_link:
    mass: 2.0e-06
    com_xyz: [0.0, 0.0, 0.0]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 1.1e-09, ixy: 0.0, ixz: 0.0, iyy: 1.1e-09, iyz: 0.0, izz: 1.1e-09}
  RThumb2_link:
    mass: 2.0e-06
    com_xyz: [0.0, 0.0, 0.0]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 1.1e-09, ixy: 0.0, ixz: 0.0, iyy: 1.1e-09, iyz: 0.0, izz: 1.1e-09}
  RThumb1_link:
    mass: 2.0e-06
    com_xyz: [0.0, 0.0, 0.0]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 1.1e-09, ixy: 0.0, ixz: 0.0, iyy: 1.1e-09, iyz: 0.0, izz: 1.1e-09}
  LThumb2_link:
    mass: 2.0e-06
    com_xyz: [0.0, 0.0, 0.0]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 1.1e-09, ixy: 0.0, ixz: 0.0, iyy: 1.1e-09, iyz: 0.0, izz: 1.1e-09}
  WheelFL_link:
    mass: 1.58028
    com_xyz: [0.0, 0.0, 0.0]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 0.00299756, ixy: 6.3068e-07, ixz: 5.56903e-06, iyy: 0.00303229, iyz: -9.0408e-07, izz: 0.00296585}
  WheelB_link:
    mass: 1.58028
    com_xyz: [0.0, 0.0, 0.0]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 0.00299756, ixy: 6.3068e-07, ixz: 5.56903e-06, iyy: 0.00303229, iyz: -9.0408e-07, izz: 0.00296585}
  WheelFR_link:
    mass: 1.58028
    com_xyz: [0.0, 0.0, 0.0]
    com_rpy: [0.0, 0.0, 0.0]
    inertia: {ixx: 0.00299756, ixy: 6.3068e-07, ixz: 5.56903e-06, iyy: 0.00303229, iyz: -9.0408e-07, izz: 0.00296585}
joints:
- name: HeadYaw
  type: revolute
  parent: torso
  child: Neck
  origin_xyz: [-0.038, 0.0, 0.1699]
  origin_rpy: [0.0, 0.0, 0.0]
  axis: [0.0, 0.0, 1.0]
  limit: {effort: 5.428, lower: -2.08567, upper: 2.08567, velocity: 7.33998}
- name: HeadPitch
  type: revolute
  parent: Neck
  child: Head
  origin_xyz: [0.0, 0.0, 0.0]
  origin_rpy: [0.0, 0.0, 0.0]
  axis: [0.0, 1.0, 0.0]
  limit: {effort: 2.666, lower: -0.706858, upper: 0.637045, velocity: 9.22756}
- name: HipRoll
  type: revolute
  parent: torso
  child: Hip
  origin_xyz: [2.0e-05, 0.0, -0.139]
  origin_rpy: [0.0, 0.0, 0.0]
  axis: [1.0, 0.0, 0.0]
  limit: {effort: 10.1884, lower: -0.514872, upper: 0.514872, velocity: 2.27032}
- name: HipPitch
  type: revolute
  parent: Hip
  child: Pelvis
  origin_xyz: [0.0, 0.0, -0.079]
  origin_rpy: [0.0, 0.0, 0.0]
  axis: [0.0, 1.0, 0.0]
  limit: {effort: 19.787, lower: -1.03847, upper: 1.03847, velocity: 2.93276}
- name: KneePitch
  type: revolute
  parent: Pelvis
  child: Tibia
  origin_xyz: [0.0, 0.0, -0.268]
  origin_rpy: [0.0, 0.0, 0.0]
  axis: [0.0, 1.0, 0.0]
  limit: {effort: 27.702, lower: -0.514872, upper: 0.514872, velocity: 2.93276}
- name: base_link_fixedjoint
  type: fixed
  parent: base_link
  child: torso
  origin_xyz: [0.0, 0.0, 0.0]
  origin_rpy: [0.0, 0.0, 0.0]
- name: LShoulderPitch
  type: revolute
  parent: torso
  child: LShoulder
  origin_xyz: [-0.057, 0.14974, 0.08682]
  origin_rpy: [0.0, 0.0, 0.0]
  axis: [0.0, 1.0, 0.0]
  limit: {effort: 5.428, lower: -2.08567, upper: 2.08567, velocity: 7.33998}
- name: LShoulderRoll
  type: revolute
  parent: LShoulder
  child: LBicep
  origin_xyz: [0.0, 0.0, 0.0]
  origin_rpy: [0.0, 0.0, 0.0]
  axis: [0.0, 0.0, 1.0]
  limit: {effort: 2.666, lower: 0.00872665, upper: 1.56207, velocity: 9.22756}
- name: LElbowYaw
  type: revolute
  parent: LBicep
  child: LElbow
  origin_xyz: [0.1812, 0.015, 0.00013]
  origin_rpy: [0.0, -0.157079, 0.0]
  axis: [1.0, 0.0, 0.0]
  limit: {effort: 5.428, lower: -2.08567, upper: 2.08567, velocity: 7.33998}
- name: LElbowRoll
  type: revolute
  parent: LElbow
  child: LForeArm
  origin_xyz: [0.0, 0.0, 0.0]
  origin_rpy: [0.0, 0.0, 0.0]
  axis: [0.0, 0.0, 1.0]
  limit: {effort: 2.666, lower: -1.56207, upper: -0.00872665, velocity: 9.22756}
- name: LWristYaw
  type: revolute
  parent: LForeArm
  child: l_wrist
  origin_xyz: [0.15, 0.0, 0.0]
  origin_rpy: [0.0, 0.0, 0.0]
  axis: [1.0, 0.0, 0.0]
  limit: {effort: 0.2014, lower: -1.82387, upper: 1.82387, velocity: 17.3835}
- name: LHand
  type: revolute
  parent: l_wrist
  child: l_gripper
  origin_xyz: [0.025, 0.0, 0.0]
  origin_rpy: [0.0, 0.0, 0.0]
  axis: [1.0, 0.0, 0.0]
  limit: {effort: 0.144, lower: 0.02, upper: 0.98, velocity: 12.56}
- name: RShoulderPitch
  type: revolute
  parent: torso
  child: RShoulder
  origin_xyz: [-0.057, -0.14974, 0.08682]
  origin_rpy: [0.0, 0.0, 0.0]
  axis: [0.0, 1.0, 0.0]
  limit: {effort: 5.428, lower: -2.08567, upper: 2.08567, velocity: 7.33998}
- name: RShoulderRoll
  type: revolute
  parent: RShoulder
  child: RBicep
  origin_xyz: [0.0, 0.0, 0.0]
  origin_rpy: [0.0, 0.0, 0.0]
  axis: [0.0, 0.0, 1.0]
  limit: {effort: 2.666, lower: -1.56207, upper: -0.00872665, velocity: 9.22756}
- name: RElbowYaw
  type: revolute
  parent: RBicep
  child: RElbow
  origin_xyz: [0.1812, -0.015, 0.00013]
  origin_rpy: [0.0, -0.157079, 0.0]
  axis: [1.0, 0.0, 0.0]
  limit: {effort: 5.428, lower: -2.08567, upper: 2.08567, velocity: 7.33998}
- name: RElbowRoll
  type: revolute
  parent: RElbow
  child: RForeArm
  origin_xyz: [0.0, 0.0, 0.0]
  origin_rpy: [0.0, 0.0, 0.0]
  axis: [0.0, 0.0, 1.0]
  limit: {effort: 2.666, lower: 0.00872665, upper: 1.56207, velocity: 9.22756}
- name: RWristYaw
  type: revolute
  parent: RForeArm
  child: r_wrist
  origin_xyz: [0.15, 0.0, 0.0]
  origin_rpy: [0.0, 0.0, 0.0]
  axis: [1.0, 0.0, 0.0]
  limit: {effort: 0.2014, lower: -1.82387, upper: 1.82387, velocity: 17.3835}
- name: RHand
  type: revolute
  parent: r_wrist
  child: r_gripper
  origin_xyz: [0.025, 0.0, 0.0]
  origin_rpy: [0.0, 0.0, 0.0]
  axis: [1.0, 0.0, 0.0]
  limit: {effort: 0.144, lower: 0.02, upper: 0.98, velocity: 12.56}
- name: RFinger41
  type: continuous
  parent: r_wrist
  child: RFinger41_link
  origin_xyz: [0.074, -0.0309, 0.0]
  origin_rpy: [1.74402, 1.04064, -0.0683394]
  axis: [0.0, 0.0, 1.0]
- name: LFinger42
  type: continuous
  parent: LFinger41_link
  child: LFinger42_link
  origin_xyz: [0.018, 0.0, 0.0]
  origin_rpy: [0.0, 0.0, -1.0472]
  axis: [0.0, 0.0, 1.0]
- name: RFinger12
  type: continuous
  parent: RFinger11_link
  child: RFinger12_link
  origin_xyz: [0.018, 0.0, 0.0]
  origin_rpy: [0.0, 0.0, -1.0472]
  axis: [0.0, 0.0, 1.0]
- name: LFinger33
  type: continuous
  parent: LFinger32_link
  child: LFinger33_link
  origin_xyz: [0.018, 0.0, 0.0]
  origin_rpy: [0.0, 0.0, -1.0472]
  axis: [0.0, 0.0, 1.0]
- name: RFinger31
  type: continuous
  parent: r_wrist
  child: RFinger31_link
  origin_xyz: [0.0833, -0.0123, 0.004]
  origin_rpy: [1.67523, 1.04483, 0.029316]
  axis: [0.0, 0.0, 1.0]
- name: LFinger21
  type: continuous
  parent: l_wrist
  child: LFinger21_link
  origin_xyz: [0.0873, -0.0073, 0.006]
  origin_rpy: [1.5708, 1.0472, -0.061086]
  axis: [0.0, 0.0, 1.0]
- name: RFinger32
  type: continuous
  parent: RFinger31_link
  child: RFinger32_link
  origin_xyz: [0.018, 0.0, 0.0]
  origin_rpy: [0.0, 0.0, -1.0472]
  axis: [0.0, 0.0, 1.0]
- name: LFinger13
  type: continuous
  parent: LFinger12_link
  child: LFinger13_link
  origin_xyz: [0.018, 0.0, 0.0]
  origin_rpy: [0.0, 0.0, -1.0472]
  axis: [0.0, 0.0, 1.0]
- name: LFinger32
  type: continuous
  parent: LFinger31_link
  child: LFinger32_link
  origin_xyz: [0.018, 0.0, 0.0]
  origin_rpy: [0.0, 0.0, -1.0472]
  axis: [0.0, 0.0, 1.0]
- name: LFinger11
  type: continuous
  parent: l_wrist
  child: LFinger11_link
  origin_xyz: [0.0821, -0.0268, 0.004]
  origin_rpy: [1.74402, 1.04064, -0.0334335]
  axis: [0.0, 0.0, 1.0]
- name: RFinger22
  type: continuous
  parent: RFinger21_link
  child: RFinger22_link
  origin_xyz: [0.018, 0.0, 0.0]
  origin_rpy: [0.0, 0.0, -1.0472]
  axis: [0.0, 0.0, 1.0]
- name: RFinger13
  type: continuous
  parent: RFinger12_link
  child: RFinger13_link
  origin_xyz: [0.018, 0.0, 0.0]
  origin_rpy: [0.0, 0.0, -1.0472]
  axis: [0.0, 0.0, 1.0]
- name: LFinger22
  type: continuous
  parent: LFinger21_link
  child: LFinger22_link
  origin_xyz: [0.018, 0.0, 0.0]
  origin_rpy: [0.0, 0.0, -1.0472]
  axis: [0.0, 0.0, 1.0]
- name: RFinger21
  type: continuous
  parent: r_wrist
  child: RFinger21_link
  origin_xyz: [0.0873, 0.0073, 0.006]
  origin_rpy: [1.5708, 1.0472, 0.061086]
  axis: [0.0, 0.0, 1.0]
- name: LFinger41
  type: continuous
  parent: l_wrist
  child: LFinger41_link
  origin_xyz: [0.074, 0.0309, 0.0]
  origin_rpy: [1.39757, 1.04064, 0.0683394]
  axis: [0.0, 0.0, 1.0]
- name: LFinger12
  type: continuous
  parent: LFinger11_link
  child: LFinger12_link
  origin_xyz: [0.018, 0.0, 0.0]
  origin_rpy: [0.0, 0.0, -1.0472]
  axis: [0.0, 0.0, 1.0]
- name: RFinger23
  type: continuous
  parent: RFinger22_link
  child: RFinger23_link
  origin_xyz: [0.018, 0.0, 0.0]
  origin_rpy: [0.0, 0.0, -1.0472]
  axis: [0.0, 0.0, 1.0]
- name: RFinger11
  type: continuous
  parent: r_wrist
  child: RFinger11_link
  origin_xyz: [0.0821, 0.0268, 0.004]
  origin_rpy: [1.39757, 1.04064, 0.0334335]
  axis: [0.0, 0.0, 1.0]
- name: LFinger23
  type: continuous
  parent: LFinger22_link
  child: LFinger23_link
  origin_xyz: [0.018, 0.0, 0.0]
  origin_rpy: [0.0, 0.0, -1.0472]
  axis: [0.0, 0.0, 1.0]
- name: LFinger43
  type: continuous
  parent: LFinger42_link
  child: LFinger43_link
  origin_xyz: [0.018, 0.0, 0.0]
  origin_rpy: [0.0, 0.0, -1.0472]
  axis: [0.0, 0.0, 1.0]
- name: RFinger43
  type: continuous
  parent: RFinger42_link
  child: RFinger43_link
  origin_xyz: [0.018, 0.0, 0.0]
  origin_rpy: [0.0, 0.0, -1.0472]
  axis: [0.0, 0.0, 1.0]
- name: RFinger42
  type: continuous
  parent: RFinger41_link
  child: RFinger42_link
  origin_xyz: [0.018, 0.0, 0.0]
  origin_rpy: [0.0, 0.0, -1.0472]
  axis: [0.0, 0.0, 1.0]
- name: LFinger31
  type: continuous
  parent: l_wrist
  child: LFinger31_link
  origin_xyz: [0.0833, 0.0123, 0.004]
  origin_rpy: [1.46636, 1.04483, -0.029314]
  axis: [0.0, 0.0, 1.0]
- name: RFinger33
  type: continuous
  parent: RFinger32_link
  child: RFinger33_link
  origin_xyz: [0.018, 0.0, 0.0]
  origin_rpy: [0.0, 0.0, -1.0472]
  axis: [0.0, 0.0, 1.0]
- name: LThumb1
  type: continuous
  parent: l_wrist
  child: LThumb1_link
  origin_xyz: [0.0482, -0.0357, -0.0199]
  origin_rpy: [-1.95836, 0.60626, 0.533978]
  axis: [0.0, 0.0, 1.0]
- name: RThumb2
  type: continuous
  parent: RThumb1_link
  child: RThumb2_link
  origin_xyz: [0.022, 0.0, 0.0]
  origin_rpy: [0.0, 0.0, -1.0472]
  axis: [0.0, 0.0, 1.0]
- name: RThumb1
  type: continuous
  parent: r_wrist
  child: RThumb1_link
  origin_xyz: [0.0482, 0.0357, -0.0199]
  origin_rpy: [-1.18323, 0.60626, -0.533978]
  axis: [0.0, 0.0, 1.0]
- name: LThumb2
  type: continuous
  parent: LThumb1_link
  child: LThumb2_link
  origin_xyz: [0.022, 0.0, 0.0]
  origin_rpy: [0.0, 0.0, -1.0472]
  axis: [0.0, 0.0, 1.0]
- name: WheelFL
  type: continuous
  parent: Tibia
  child: WheelFL_link
  origin_xyz: [0.09, 0.155, -0.264]
  origin_rpy: [0.0, 0.0, 1.07517]
  axis: [1.0, 0.0, 0.0]
  limit: {effort: 3.25, lower: 0.0, upper: 0.0, velocity: 6.28319}
- name: WheelB
  type: continuous
  parent: Tibia
  child: WheelB_link
  origin_xyz: [-0.17, 0.0, -0.264]
  origin_rpy: [0.0, 0.0, -3.14159]
  axis: [1.0, 0.0, 0.0]
  limit: {effort: 3.25, lower: 0.0, upper: 0.0, velocity: 6.28319}
- name: WheelFR
  type: continuous
  parent: Tibia
  child: WheelFR_link
  origin_xyz: [0.09, -0.155, -0.264]
  origin_rpy: [0.0, 0.0, -1.07517]
  axis: [1.0, 0.0, 0.0]
  limit: {effort: 3.25, lower: 0.0, upper: 0.0, velocity: 6.28319}
imu_frames:
- name: Accelerometer_sensor_fixedjoint
  type: fixed
  parent: torso
  child: ImuTorsoAccelerometer_frame
  origin_xyz: [0.00239, -0.03575, 0.00626]
  origin_rpy: [0.0, 0.0, 0.0]
- name: AccelerometerBase_sensor_fixedjoint
  type: fixed
  parent: Tibia
  child: ImuBaseAccelerometer_frame
  origin_xyz: [0.0147, -0.0017, -0.26319]
  origin_rpy: [0.0, 0.0, 0.0]
- name: Gyrometer_sensor_fixedjoint
  type: fixed
  parent: torso
  child: ImuTorsoGyrometer_frame
  origin_xyz: [0.00204, -0.03491, -0.00959]
  origin_rpy: [0.0, 0.0, 0.0]
# ------------------------------------------------------------------------------------------------
# Toolbox additions (not in the source URDF)
# ------------------------------------------------------------------------------------------------
mobile_base:
  root: Tibia                 # the wheeled base: the floating base of the simulation
  # Wheel radius, m. The source has no meshes; 0.07 m is the axle height above the ground given in the
  # reference parameters (medium confidence), consistent with the base IMU (at axle height) being
  # "about 0.07 m above the ground". Contact point = wheel centre - radius * up.
  wheel_radius: 0.07
  wheels:                     # toolbox wheel name (as in configs/robots/pepper.yaml) -> URDF joint
    front_left: WheelFL
    front_right: WheelFR
    back: WheelB
  imu_frame: AccelerometerBase_sensor_fixedjoint   # base IMU (accelerometer), an entry of imu_frames
postures:
  # Standing posture "StandInit", joint angles in rad (reference parameters); unlisted joints are 0.
  StandInit:
    HeadPitch: -0.2117
    HeadYaw: -0.0077
    HipPitch: -0.0261
    HipRoll: -0.0046
    KneePitch: 0.0
    LElbowRoll: -0.5185
    LElbowYaw: -1.2180
    LHand: 0.5896
    LShoulderPitch: 1.58
    LShoulderRoll: 0.1166
    LWristYaw: -0.0307
    RElbowRoll: 0.5185
    RElbowYaw: 1.2257
    RHand: 0.5888
    RShoulderPitch: 1.58
    RShoulderRoll: -0.1150
    RWristYaw: 0.0276
