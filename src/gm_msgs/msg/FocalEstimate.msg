# Odometry -> estimator: the focal length self-calibrated from the fundamental matrices of frame pairs
# (the singular values of E = K^T F K are equal for the true focal; gm_odometry.self_calibration).
std_msgs/Header header      # stamp of the latest frame used
float32 focal_px
float32 vfov_deg
float32 rel_std             # standard deviation of log(focal) (~ relative error); inf when undetermined
float32 confidence          # [0, 1]
bool well_posed             # false: rotation-only / degenerate motion so far; do not use focal_px
uint32 pairs_used
string reason               # why not well posed
