# Parameters of every node of the pipeline, at their defaults. Generated from the
# nodes' specs by `python -m stewart_vision.ros.node_specs --write`; edit a
# copy and pass it with `--ros-args --params-file <file>`.
/**/sim:
  ros__parameters: {platform_file: '', mode: demo, frame_rate_hz: 10.0, tick_rate_hz: 100.0,
    real_time_factor: 1.0, lockstep: true, lockstep_timeout_s: 1.0, demo_fraction: 0.8,
    start_time_s: 1.0}
/**/camera_a:
  ros__parameters:
    camera_name: camera_a
    backend: mujoco
    width: 640
    height: 480
    rate_hz: 10.0
    qos: sensor_data
    platform_file: ''
    frame_id: ''
    camera_info_url: ''
    camera_info_file: ''
    compressed: {jpeg_quality: 80}
    extrinsics_file: ''
    mujoco:
      trigger: sync
      phase_s: 0.0
      jitter_s: 0.0
      supersample: 1
      encoding: rgb8
      jpeg_quality: 80
      readout_s: 0.0
      exposure_s: 0.0
      distortion: [0.0, 0.0, 0.0, 0.0, 0.0]
    v4l2: {device: /dev/video0, pixel_format: auto, exposure_auto: keep, exposure_time_us: -1,
      focus_auto: keep, focus_absolute: -1, white_balance_auto: keep, white_balance_temperature: -1,
      gain: -1}
    file: {path: '', loop: true}
    bag: {path: '', topic: '', camera_info_topic: '', replay_rate: 1.0, replay_start_s: 0.0,
      replay_delay_s: 2.0}
/**/camera_b:
  ros__parameters:
    camera_name: camera_b
    backend: mujoco
    width: 640
    height: 480
    rate_hz: 10.0
    qos: sensor_data
    platform_file: ''
    frame_id: ''
    camera_info_url: ''
    camera_info_file: ''
    compressed: {jpeg_quality: 80}
    extrinsics_file: ''
    mujoco:
      trigger: sync
      phase_s: 0.0
      jitter_s: 0.0
      supersample: 1
      encoding: rgb8
      jpeg_quality: 80
      readout_s: 0.0
      exposure_s: 0.0
      distortion: [0.0, 0.0, 0.0, 0.0, 0.0]
    v4l2: {device: /dev/video0, pixel_format: auto, exposure_auto: keep, exposure_time_us: -1,
      focus_auto: keep, focus_absolute: -1, white_balance_auto: keep, white_balance_temperature: -1,
      gain: -1}
    file: {path: '', loop: true}
    bag: {path: '', topic: '', camera_info_topic: '', replay_rate: 1.0, replay_start_s: 0.0,
      replay_delay_s: 2.0}
/**/camera_c:
  ros__parameters:
    camera_name: camera_c
    backend: mujoco
    width: 640
    height: 480
    rate_hz: 10.0
    qos: sensor_data
    platform_file: ''
    frame_id: ''
    camera_info_url: ''
    camera_info_file: ''
    compressed: {jpeg_quality: 80}
    extrinsics_file: ''
    mujoco:
      trigger: sync
      phase_s: 0.0
      jitter_s: 0.0
      supersample: 1
      encoding: rgb8
      jpeg_quality: 80
      readout_s: 0.0
      exposure_s: 0.0
      distortion: [0.0, 0.0, 0.0, 0.0, 0.0]
    v4l2: {device: /dev/video0, pixel_format: auto, exposure_auto: keep, exposure_time_us: -1,
      focus_auto: keep, focus_absolute: -1, white_balance_auto: keep, white_balance_temperature: -1,
      gain: -1}
    file: {path: '', loop: true}
    bag: {path: '', topic: '', camera_info_topic: '', replay_rate: 1.0, replay_start_s: 0.0,
      replay_delay_s: 2.0}
/**/marker_detector:
  ros__parameters:
    cameras: [camera_a, camera_b, camera_c]
    qos: sensor_data
    image_transport: raw
    use_distortion: true
    tracking: true
    detector:
      scale_factor: 30
      score_threshold: 40.0
      colour_weights: [-0.5, 1.0, -0.5]
      edge_weights: [-0.299, -0.587, -0.114]
      min_area_px: 200.0
      roi_margin_px: 8
      jpeg_quality: 0
/**/pose_estimator:
  ros__parameters:
    method: multiview
    cameras: [camera_a, camera_b, camera_c]
    platform_file: ''
    max_age_s: 0.5
    sync_window_s: 0.0
    future_tolerance_s: 0.2
    skew_compensation: true
    motion_window_sets: 8
    velocity_window_s: 1.0
    motion_weight_span_s: 0.9
    motion_weighting: auto
    readout_s: [0.0, 0.0, 0.0]
    stamp_row: first
    extrinsics_file: ''
    paper_calibration_file: ''
    min_markers: 3
    max_rms_residual_px: 0.5
    corner_noise_px: 0.03
    base_frame: base_link
/**/inverse_kinematics:
  ros__parameters: {platform_file: '', base_frame: base_link}
/**/leg_controller:
  ros__parameters:
    platform_file: ''
    target_xyz_m: [0.0, 0.0, 0.0]
    target_rpy_rad: [0.0, 0.0, 0.0]
    gain_per_s: 2.0
    max_correction_m: 0.005
    feedback_timeout_s: 1.0
    command_rate_hz: 20.0
/**/monitor:
  ros__parameters:
    cameras: [camera_a, camera_b, camera_c]
    period_s: 1.0
/**/viewer:
  ros__parameters:
    cameras: [camera_a, camera_b, camera_c]
    platform_file: ''
    foxglove: true
    foxglove_port: 8765
    scene_rate_hz: 10.0
    image_rate_hz: 5.0
    image_max_width: 640
    jpeg_quality: 80
