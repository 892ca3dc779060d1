# Odometry's answer to a BiasTarget: the biased RANSAC re-run for every frame pair of a window.
std_msgs/Header header
uint32 window_id            # copied from the BiasTarget
uint32 iteration            # copied from the BiasTarget
float32 bias_weight         # b_cVAE used
gm_msgs/CameraDelta[] deltas
