# The estimator's global result for one frame. World frame: z up, metres (docs/CONVENTIONS.md).
std_msgs/Header header      # stamp of the source image; frame_id = "world"
uint64 frame_index
uint32 window_id
uint32 iteration            # refinement iteration that produced this estimate
bool converged              # cVAE and odometry camera paths agreed within tolerance
bool final                  # this frame will not be re-estimated
bool person_detected        # false: the frame had no detection; body fields are interpolated/held
string mode                 # "cvae", "static_unknown", "static_known"
string variant              # e.g. "complete", "cvae", "odometry"
string detector             # detector that fed this estimate (simulated ones are marked "SIMULATED:...")
bool known_intrinsics       # true: focal taken from CameraInfo (results labelled so), not estimated
string[] joint_names        # 24 SMPL-topology names
float32[] joints            # world metres, length 72
float32[] local_rotations   # per joint parent-relative rotation quaternion (x, y, z, w), length 96;
                            # joint 0 = root orientation in world (gm_estimator Motion convention)
float32[] beta              # body shape coefficients of the skeleton model (bone lengths)
geometry_msgs/Pose root_pose    # pelvis position and orientation in world
geometry_msgs/Pose camera_pose  # T_world_camera
float32 focal_px
float32 unit_focal          # focal_px / image height
float32 vfov_deg
uint32 image_width
uint32 image_height
float32[] foot_contact      # probability per foot (left_foot, right_foot)
float32 reprojection_error_px   # mean over confident keypoints, NaN if none
