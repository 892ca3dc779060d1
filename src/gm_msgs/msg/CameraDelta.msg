# Relative camera motion between two frames, from visual odometry.
# Convention: a point in camera frame a (earlier) maps to camera frame b (later) as
#   p_b = R_ba * p_a + t_ba,   t_ba is a unit vector (scale unknown) when translation_known.

uint8 MODEL_NONE=0          # no model could be fitted (see reason)
uint8 MODEL_FUNDAMENTAL=1   # general motion: R and unit t from E = C^T F C
uint8 MODEL_HOMOGRAPHY=2    # rotation-dominant or planar pair: R only, translation unknown
uint8 MODEL_STATIC=3        # no camera motion: R = I, t = 0

std_msgs/Header header      # stamp of frame b; frame_id = camera optical frame
uint64 frame_index_a        # earlier frame
uint64 frame_index_b        # later frame
builtin_interfaces/Time stamp_a
uint8 model
bool valid                  # false: R and t carry no information
bool translation_known      # false for homography / static / invalid deltas
string reason               # human-readable why (e.g. "too few matches (12 < 30)")
geometry_msgs/Quaternion rotation   # R_ba
geometry_msgs/Vector3 translation   # t_ba (unit, or zero)
uint32 num_matches
uint32 num_inliers
float32 median_shift_px     # median image displacement of inlier matches
float32 score               # RANSAC quality d_RANSAC of the chosen hypothesis (lower is better)
float32 focal_px            # focal length used to form E
uint32 window_id            # 0 and iteration 0: the unbiased stream
uint32 iteration
float32 bias_weight         # b_cVAE used for this delta
