# Reference 3x3 Stewart platform: the one description that the MuJoCo model, the pose
# estimator and the inverse kinematics are all built from. SI units: metres and radians.
# Base frame (REP 103): origin at the centre of the lower joints' plane, z up.
# Plate frame: origin at the centre of the upper joints' plane, z along the plate normal.
platform:
  # Upper joints A, B, C on the top plate, radius Lp, 120 degrees apart; A at phase_rad.
  upper_joint_radius_m: 0.15
  upper_joint_phase_rad: 1.5707963267948966   # A on +y; B and C follow counter-clockwise
  # Six lower joints on the base: the pair of legs that meets at an upper joint starts at the
  # joint's angle plus and minus half_spread_rad on the base circle.
  lower_joint_radius_m: 0.25
  lower_joint_half_spread_rad: 0.6981317007977318   # 40 degrees
  home_height_m: 0.25          # plate origin above base origin at the home pose
  # Per leg (1..6) the fixed parts of the joint-to-joint distance (paper eqs. 17-22):
  # L_i = upper_joint_height + lower_joint_height + motor_min_length + extension Lb_i.
  upper_joint_height_m: [0.02, 0.02, 0.02, 0.02, 0.02, 0.02]
  lower_joint_height_m: [0.03, 0.03, 0.03, 0.03, 0.03, 0.03]
  motor_min_length_m: [0.18, 0.18, 0.18, 0.18, 0.18, 0.18]
  stroke_m: [0.0, 0.14]        # allowed extension Lb_i, min and max
  plate_radius_m: 0.2          # drawn plate disc
  plate_mass_kg: 2.0

marker:
  side_m: 0.04
  # Marker top surface above the plate origin (the upper joint plane), along the plate normal.
  height_m: 0.012
  # Turn of each square about the plate normal, against the radial direction through its joint.
  # Slanted edges (as in ISO 12233 edge metrology) let sub-pixel edge fits average out the
  # renderer's coverage steps; any value works for the estimator.
  yaw_rad: 0.2617993877991494   # 15 degrees
  # A mid green square on a light matte plate: the colour finds and identifies the square,
  # and its luminance contrast (about 0.3 against 0.8) carries the sub-pixel edge fit, since
  # webcams subsample and compress the colour (YUYV 4:2:2, MJPEG 4:2:0) but keep the luma at
  # full resolution (docs/real-cameras.md has the measurements).
  rgb: [0.05, 0.4, 0.1]         # linear material colour in [0, 1]
  plate_rgb: [0.8, 0.8, 0.8]

cameras:
  names: [camera_a, camera_b, camera_c]      # looking at A, B, C
  # Each camera sits on the normal through its marker at the home pose, this far above the
  # marker, looking straight down, with the image's up direction pointing radially outward.
  height_above_marker_m: 0.2
  # Vertical field of view; 0 chooses the smallest one that keeps the marker in view over the
  # motion envelope (with margin_px to spare at the top and bottom of the image).
  fovy_rad: 0.0
  margin_px_fraction: 0.04

envelope:
  # Motion envelope about the home pose: the demo trajectory stays inside it, the field of
  # view is chosen to cover it, and random test poses are drawn from it.
  translation_m: 0.025
  rotation_rad: 0.13962634015954636   # 8 degrees about each axis
