# Local (root-relative, metric) 3D pose of one person in one image.
# Positions are centred on the mid-hip point, in metres, with axes parallel to the camera
# optical frame (x right, y down, z forward), as BlazePose world landmarks are.

std_msgs/Header header      # stamp and frame_id of the source image
uint64 frame_index          # 0-based index of the source frame
string detector             # producing detector; simulated outputs start with "SIMULATED:"
bool person_detected        # false: no person; arrays empty
string[] names              # landmark names, length N (same layout as Keypoints2D)
float32[] xyz               # metres, length 3N, (x0, y0, z0, x1, ...)
float32[] confidence        # [0, 1], length N
