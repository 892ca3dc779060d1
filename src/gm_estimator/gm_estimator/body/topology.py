"""Joint topology shared by every part of gm (docs/CONVENTIONS.md).

24 joints in SMPL order and naming, and the 33 BlazePose landmark names. This module
has no dependencies so that detectors, odometry-free tools and the estimator agree on
one definition.
"""

JOINT_NAMES: tuple[str, ...] = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee",
    "spine2", "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot",
    "neck", "left_collar", "right_collar", "head", "left_shoulder", "right_shoulder",
    "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hand", "right_hand",
)
"""The 24 body joints, SMPL order."""

PARENTS: tuple[int, ...] = (
    -1, 0, 0, 0, 1, 2,
    3, 4, 5, 6, 7, 8,
    9, 9, 9, 12, 13, 14,
    16, 17, 18, 19, 20, 21,
)
"""Parent index of each joint (-1 for the root, pelvis)."""

NUM_JOINTS = len(JOINT_NAMES)
JOINT_INDEX = {name: i for i, name in enumerate(JOINT_NAMES)}

# Left/right pairs, used for mirroring augmentation.
MIRROR_PAIRS: tuple[tuple[int, int], ...] = tuple(
    (JOINT_INDEX[n], JOINT_INDEX["right_" + n[5:]]) for n in JOINT_NAMES if n.startswith("left_")
)

FOOT_JOINTS: tuple[int, int] = (JOINT_INDEX["left_foot"], JOINT_INDEX["right_foot"])
ANKLE_JOINTS: tuple[int, int] = (JOINT_INDEX["left_ankle"], JOINT_INDEX["right_ankle"])

BLAZEPOSE_NAMES: tuple[str, ...] = (
    "nose", "left_eye_inner", "left_eye", "left_eye_outer", "right_eye_inner",
    "right_eye", "right_eye_outer", "left_ear", "right_ear", "mouth_left", "mouth_right",
    "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist",
    "right_wrist", "left_pinky", "right_pinky", "left_index", "right_index",
    "left_thumb", "right_thumb", "left_hip", "right_hip", "left_knee", "right_knee",
    "left_ankle", "right_ankle", "left_heel", "right_heel", "left_foot_index",
    "right_foot_index",
)
"""MediaPipe BlazePose's 33 landmarks, in its PoseLandmark order."""

NUM_BLAZEPOSE = len(BLAZEPOSE_NAMES)
BLAZEPOSE_INDEX = {name: i for i, name in enumerate(BLAZEPOSE_NAMES)}
