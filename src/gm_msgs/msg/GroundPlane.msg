# Odometry -> estimator: the ground's up direction in one frame's camera, from the scene points of a
# wide-baseline frame pair (the inliers of its fundamental matrix, triangulated; the dominant plane whose
# normal is near the camera's own up; gm_odometry.ground_plane). It fixes the camera's pitch and roll,
# which the image of the person alone does not.
std_msgs/Header header      # stamp of frame b; frame_id = camera optical frame
uint64 frame_index_a        # earlier frame of the pair
uint64 frame_index_b        # the frame whose camera `up` is expressed in
bool valid                  # false: up carries no information (see reason)
string reason               # why not valid (e.g. "parallax 0.31 deg < 0.75")
geometry_msgs/Vector3 up    # unit normal of the plane, pointing up, optical frame of frame b (x right, y down, z forward)
float32 parallax_deg        # median angle between the two rays of the triangulated points
uint32 num_points           # triangulated points in front of both cameras
uint32 num_inliers          # points on the plane
float32 focal_px            # focal length used
