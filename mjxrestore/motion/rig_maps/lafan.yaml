# Ubisoft LaFAN1-style rigs (Hips, LeftUpLeg, LeftLeg, LeftFoot, LeftToe, Spine, Spine1, Spine2,
# Neck, Head, LeftShoulder, LeftArm, LeftForeArm, LeftHand, and the right side).
Pelvis: Hips
L_Hip: LeftUpLeg
R_Hip: RightUpLeg
Spine1: Spine
L_Knee: LeftLeg
R_Knee: RightLeg
Spine2: Spine1
L_Ankle: LeftFoot
R_Ankle: RightFoot
Spine3: Spine2
L_Foot: LeftToe
R_Foot: RightToe
Neck: Neck
L_Collar: LeftShoulder
R_Collar: RightShoulder
Head: Head
L_Shoulder: LeftArm
R_Shoulder: RightArm
L_Elbow: LeftForeArm
R_Elbow: RightForeArm
L_Wrist: LeftHand
R_Wrist: RightHand
