"""The tracked body segments and the ``cmu_mb`` rig bones grouped onto them (DESIGN.md section 4).

Tables only, shared by the subject model (:mod:`pipeline.body.subject`) and its tracking proxy
(:mod:`pipeline.body.proxy`): which rig bones make each segment, which skeleton joint moves it, which
skeleton joint carries each rig bone's skin weight, and which rig bone's tail is each skeleton end site.
Joint names follow :mod:`pipeline.body.skeleton` (CMU MotionBuilder names).
"""

from __future__ import annotations

# Tracked segments (DESIGN.md section 4) and the cmu_mb rig bones grouped onto each.
SEGMENT_BONES: dict[str, tuple[str, ...]] = {
    "torso": (
        "Hips",
        "LowerBack",
        "Spine",
        "Spine1",
        "LHipJoint",
        "RHipJoint",
        "LeftShoulder",
        "RightShoulder",
    ),
    "head": ("Neck", "Neck1", "Head"),
    "left_upper_arm": ("LeftArm",),
    "left_forearm": ("LeftForeArm",),
    "left_hand": ("LeftHand", "LThumb", "LeftFingerBase", "LeftHandFinger1"),
    "right_upper_arm": ("RightArm",),
    "right_forearm": ("RightForeArm",),
    "right_hand": ("RightHand", "RThumb", "RightFingerBase", "RightHandFinger1"),
    "left_thigh": ("LeftUpLeg",),
    "left_calf": ("LeftLeg",),
    "left_foot": ("LeftFoot", "LeftToeBase"),
    "right_thigh": ("RightUpLeg",),
    "right_calf": ("RightLeg",),
    "right_foot": ("RightFoot", "RightToeBase"),
}
# The skeleton joint whose transform moves each segment (the head of the segment's first bone).
SEGMENT_JOINT = {
    "torso": "Hips",
    "head": "Neck",
    "left_upper_arm": "LeftArm",
    "left_forearm": "LeftForeArm",
    "left_hand": "LeftHand",
    "right_upper_arm": "RightArm",
    "right_forearm": "RightForeArm",
    "right_hand": "RightHand",
    "left_thigh": "LeftUpLeg",
    "left_calf": "LeftLeg",
    "left_foot": "LeftFoot",
    "right_thigh": "RightUpLeg",
    "right_calf": "RightLeg",
    "right_foot": "RightFoot",
}
# cmu_mb bone -> skeleton joint that carries its skin weight (bones the skeleton lacks go to the
# nearest skeleton ancestor).
BONE_TO_JOINT = {
    "Hips": "Hips",
    "LowerBack": "Hips",
    "LHipJoint": "Hips",
    "RHipJoint": "Hips",
    "Spine": "Spine",
    "Spine1": "Spine1",
    "Neck": "Neck",
    "Neck1": "Neck",
    "Head": "Head",
    "LeftShoulder": "LeftShoulder",
    "LeftArm": "LeftArm",
    "LeftForeArm": "LeftForeArm",
    "LeftHand": "LeftHand",
    "LThumb": "LeftHand",
    "LeftFingerBase": "LeftHand",
    "LeftHandFinger1": "LeftHand",
    "RightShoulder": "RightShoulder",
    "RightArm": "RightArm",
    "RightForeArm": "RightForeArm",
    "RightHand": "RightHand",
    "RThumb": "RightHand",
    "RightFingerBase": "RightHand",
    "RightHandFinger1": "RightHand",
    "LeftUpLeg": "LeftUpLeg",
    "LeftLeg": "LeftLeg",
    "LeftFoot": "LeftFoot",
    "LeftToeBase": "LeftToeBase",
    "RightUpLeg": "RightUpLeg",
    "RightLeg": "RightLeg",
    "RightFoot": "RightFoot",
    "RightToeBase": "RightToeBase",
}
# Skeleton end sites: the tail of a rig bone.
END_SITES = {
    "HeadEnd": "Head",
    "LeftHandEnd": "LeftHand",
    "RightHandEnd": "RightHand",
    "LeftToeEnd": "LeftToeBase",
    "RightToeEnd": "RightToeBase",
}
