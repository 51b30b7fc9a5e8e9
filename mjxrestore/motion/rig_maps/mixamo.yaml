# Adobe Mixamo characters ("mixamorig:Hips", ...). Names are matched without the "namespace:"
# prefix, so "mixamorig:", "mixamorig1:" and prefix-less exports all fit. Spine, Spine1, Spine2 are
# the three spine joints above the hips, as in SMPL.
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
L_Foot: LeftToeBase
R_Foot: RightToeBase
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
