# Terrain of a PFST-style scene: a ground plane at ground_height plus axis-aligned boxes (yaw only).
std_msgs/Header header      # frame_id = "world"
string kind                 # "flat", "single-step", "double-step"
float32 ground_height       # metres
geometry_msgs/Pose[] box_poses      # box centre and yaw rotation in world
geometry_msgs/Vector3[] box_sizes   # full extents (x, y, z) metres in the box frame
