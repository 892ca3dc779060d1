# Estimator -> odometry: the cVAE camera path of one window, as the target of the biased
# RANSAC (thesis eq. 5.21-5.23). Odometry re-runs RANSAC for each consecutive pair of
# frame_indices with d_RANSAC = d_rep + bias_weight * d_cVAE and answers with a
# CameraDeltaArray carrying the same window_id and iteration.

std_msgs/Header header      # frame_id = "world"
uint32 window_id
uint32 iteration            # 1, 2, ... (0 is reserved for the unbiased stream)
float32 bias_weight         # b_cVAE for this iteration
float32 focal_px            # the estimator's current focal length, for E = C^T F C
uint64[] frame_indices      # frames of the window, increasing, length M
geometry_msgs/Pose[] camera_poses   # T_world_camera for each frame, length M
