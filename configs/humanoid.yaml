# The simulated SMPL humanoid (mjxrestore.humanoid.mjcf.HumanoidConfig); defaults written out.
# Angles in degrees, gains in N m/rad (kp) and N m s/rad (kd), lengths in metres.
# A partial root config (mjxrestore.config): everything sits under `humanoid:`.

humanoid:
  # feet: only the foot/toe boxes touch the floor | floor: every body geom touches the floor |
  # full: floor plus self-collision (pairs touching in the rest pose excluded).
  contact_mode: feet
  timestep: 0.004166666666666667  # 1/240 s: lets contacts be stiff (solref below)
  integrator: implicitfast  # euler | implicitfast | rk4; implicitfast treats kd implicitly
  solver: newton  # newton | cg
  iterations: 4
  ls_iterations: 8
  jacobian: auto  # auto | dense | sparse

  # PD gains per gain group (mjxrestore.humanoid.skeleton.GAIN_GROUPS); ProtoMotions' SMPL values.
  kp:
    legs: 800.0
    toes: 500.0
    torso: 1000.0
    neck_arms: 500.0
    hands: 300.0
  kd:
    legs: 80.0
    toes: 50.0
    torso: 100.0
    neck_arms: 50.0
    hands: 30.0

  armature: 0.02
  damping: 0.1
  friction: 1.0  # body geoms, sliding
  floor_friction: 1.0
  # Contact softness of every geom, MuJoCo's solref [timeconst s, dampratio] and solimp [dmin,
  # dmax, width m], and the friction cone (pyramidal | elliptic); impratio > 1 makes friction
  # harder than the normal direction (less slip of a loaded foot). A time constant of 0.01 s
  # (MuJoCo's default 0.02) needs the 1/240 s step: MuJoCo keeps it at least two steps.
  solref: [0.01, 1.0]
  solimp: [0.9, 0.95, 0.001]
  cone: pyramidal
  impratio: 1.0
  # MuJoCo's integrator safety (contact time constant >= 2 steps); false: stiff contacts on a
  # coarse step
  refsafe: true

  # Hinge limits [lo, hi] in degrees, per '<SMPL joint>_<x|y|z>'; a hinge absent from the final
  # config (e.g. HumanoidConfig(joint_limits={...}) built in code) is unlimited.
  # +y flexes the knee and extends the hip, +y points the toes down, +x raises the left arm and
  # abducts the left leg, -z swings the left arm forwards and flexes the left elbow; the right
  # side mirrors the left (x and z negated).
  joint_limits:
    L_Hip_x: [-50.0, 110.0]
    L_Hip_y: [-150.0, 60.0]
    L_Hip_z: [-75.0, 75.0]
    R_Hip_x: [-110.0, 50.0]
    R_Hip_y: [-150.0, 60.0]
    R_Hip_z: [-75.0, 75.0]
    Spine1_x: [-45.0, 45.0]
    Spine1_y: [-45.0, 70.0]
    Spine1_z: [-45.0, 45.0]
    L_Knee_x: [-20.0, 20.0]
    L_Knee_y: [-5.0, 160.0]
    L_Knee_z: [-45.0, 45.0]
    R_Knee_x: [-20.0, 20.0]
    R_Knee_y: [-5.0, 160.0]
    R_Knee_z: [-45.0, 45.0]
    Spine2_x: [-45.0, 45.0]
    Spine2_y: [-45.0, 70.0]
    Spine2_z: [-45.0, 45.0]
    L_Ankle_x: [-45.0, 45.0]
    L_Ankle_y: [-50.0, 75.0]
    L_Ankle_z: [-45.0, 45.0]
    R_Ankle_x: [-45.0, 45.0]
    R_Ankle_y: [-50.0, 75.0]
    R_Ankle_z: [-45.0, 45.0]
    Spine3_x: [-45.0, 45.0]
    Spine3_y: [-45.0, 70.0]
    Spine3_z: [-45.0, 45.0]
    L_Foot_x: [-20.0, 20.0]
    L_Foot_y: [-70.0, 50.0]
    L_Foot_z: [-20.0, 20.0]
    R_Foot_x: [-20.0, 20.0]
    R_Foot_y: [-70.0, 50.0]
    R_Foot_z: [-20.0, 20.0]
    Neck_x: [-50.0, 50.0]
    Neck_y: [-60.0, 75.0]
    Neck_z: [-75.0, 75.0]
    L_Collar_x: [-30.0, 45.0]
    L_Collar_y: [-30.0, 30.0]
    L_Collar_z: [-40.0, 40.0]
    R_Collar_x: [-45.0, 30.0]
    R_Collar_y: [-30.0, 30.0]
    R_Collar_z: [-40.0, 40.0]
    Head_x: [-45.0, 45.0]
    Head_y: [-50.0, 60.0]
    Head_z: [-60.0, 60.0]
    L_Shoulder_x: [-120.0, 170.0]
    L_Shoulder_y: [-90.0, 90.0]
    L_Shoulder_z: [-150.0, 70.0]
    R_Shoulder_x: [-170.0, 120.0]
    R_Shoulder_y: [-90.0, 90.0]
    R_Shoulder_z: [-70.0, 150.0]
    L_Elbow_x: [-30.0, 30.0]
    L_Elbow_y: [-90.0, 90.0]
    L_Elbow_z: [-160.0, 10.0]
    R_Elbow_x: [-30.0, 30.0]
    R_Elbow_y: [-90.0, 90.0]
    R_Elbow_z: [-10.0, 160.0]
    L_Wrist_x: [-80.0, 80.0]
    L_Wrist_y: [-60.0, 60.0]
    L_Wrist_z: [-50.0, 50.0]
    R_Wrist_x: [-80.0, 80.0]
    R_Wrist_y: [-60.0, 60.0]
    R_Wrist_z: [-50.0, 50.0]
    L_Hand_x: [-70.0, 40.0]
    L_Hand_y: [-20.0, 20.0]
    L_Hand_z: [-30.0, 30.0]
    R_Hand_x: [-40.0, 70.0]
    R_Hand_y: [-20.0, 20.0]
    R_Hand_z: [-30.0, 30.0]

  # Optional actuator torque caps per gain group (N m), e.g. {legs: 500.0}; none by default.
  torque_limits: {}
