# Ground-truth body of a PFST-style bag. Only the simulated detector and the evaluator may read it.
std_msgs/Header header      # stamp of the image of the same frame; frame_id = "world"
uint64 frame_index
string[] joint_names        # 24 SMPL-topology names
float32[] joints            # world metres, z up, length 72
geometry_msgs/Pose root_pose
float32[] beta              # body shape coefficients
float32 height_m            # stature of the subject
bool[] foot_contact         # (left_foot, right_foot)
