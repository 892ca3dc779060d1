# Scores of an estimate against ground truth, thesis 5.6.1. NaN where a metric does not apply.
std_msgs/Header header
string sequence             # name of the scored sequence (bag)
string variant
uint32 frames_scored        # frames matched by frame_index between estimate and ground truth
float64 subject_mean_position_error_mm  # root path, limited Procrustes (yaw + one scale)
float64 camera_path_position_error_mm   # camera centres, full similarity (rotation, translation, scale)
float64 fov_error_deg                   # |vertical FoV estimate - truth|
float64 root_relative_mpjpe_mm          # root-centred joints, one global scale, no rotation
string[] extra_names
float64[] extra_values
