# 2D keypoints of one person in one image.
# Layout: BlazePose 33 landmarks (docs/CONVENTIONS.md); names[] says which.
# Pixels: u right, v down, origin top-left corner of the image.

std_msgs/Header header      # stamp and frame_id of the source image (camera optical frame)
uint64 frame_index          # 0-based index of the source frame in its stream
string detector             # producing detector, e.g. "blazepose"; simulated outputs start with "SIMULATED:"
bool person_detected        # false: no person in this frame; the arrays below are empty
uint32 image_width          # pixels
uint32 image_height         # pixels
string[] names              # landmark names, length N
float32[] u                 # pixels, length N
float32[] v                 # pixels, length N
float32[] confidence        # [0, 1], length N; 0 = missing joint
