nodes:
  simulated_detector:
    module: gm_detect.simulated_detector_node
    params: {}
  gm_odometry:
    module: gm_odometry.node
    params:
      image_topic: /camera/image_unused
      compressed_topic: /camera/image/compressed
      frame_index_source: epoch
      nominal_fps: 30.0
      image_reliability: best_effort
      image_queue_depth: 2
  gm_estimator:
    module: gm_estimator.estimator.node
    params:
      variant: complete
      window_frames: 24
      stride_frames: 20
      iterations: 6
      refine_iterations: 2
      max_refinements: 1
      odometry_timeout_s: 1.0
      delta_wait_s: 0.3
      flush_idle_s: 1.0
      shutdown_timeout_s: 30.0
      provisional_estimates: true
      first_pass_estimates: true
      max_lag_s: 1.0
      max_gap_frames: 4
  gm_camera_sim:
    module: gm_eval.camera_sim
    params:
      bag: /work/main/bags/sample
      fps: 30.0
      loop: true
      output: compressed
      ground_truth: true
      start_delay_s: 1.0
      wait_for_subscribers_s: 120.0
      wait_for_publishers:
      - /estimator/global
exit_when: []
stop_delay_s: 3.0
