# CMU Graphics Lab motion capture, BVH conversion of the ASF/AMC files (31 joints, y up, the body
# facing +z, rest pose with arms straight out to the sides). Keys are SMPL-24 joints, values the
# rig's joints. LowerBack, Neck and the shoulders sit at zero offset from their parents: their
# rotations move the segment that follows them, which is what the SMPL joint they map to rotates.
Pelvis: Hips
L_Hip: LeftUpLeg
R_Hip: RightUpLeg
Spine1: LowerBack
L_Knee: LeftLeg
R_Knee: RightLeg
Spine2: Spine
L_Ankle: LeftFoot
R_Ankle: RightFoot
Spine3: Spine1
L_Foot: LeftToeBase
R_Foot: RightToeBase
Neck: Neck1
L_Collar: LeftShoulder
R_Collar: RightShoulder
Head: Head
L_Shoulder: LeftArm
R_Shoulder: RightArm
L_Elbow: LeftForeArm
R_Elbow: RightForeArm
L_Wrist: LeftHand
R_Wrist: RightHand
L_Hand: LeftFingerBase
R_Hand: RightFingerBase
