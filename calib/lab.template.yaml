# neucf-hw: the lab's calibration, template. Copy it to calib/lab.yaml, then:
#
# 1. Camera -> table (pixel -> W, cm): `neucf calibrate --source v4l2:///dev/video0 --auto
#    --out calib/lab.yaml` writes the camera part of this file (corners, affine, homography,
#    residuals). It keeps a table_to_base block already in the file.
# 2. Table -> arm (W cm -> base m): either let the arm measure it (`neucf calibrate-arm`, README),
#    or fill in the block below by hand from a tape measure:
#      - translation (third column, metres): where W's origin, the table's bottom-right corner as
#        the camera sees it, lies in the arm's base frame (x forward, y left);
#      - the 2x2 part (m per cm): the base-frame directions of W's +x (bottom edge, toward the
#        bottom-left corner) and +y (right edge, toward the top-right corner), each of length 0.01.
#        A table square to the arm, its bottom edge facing the base: [[0, 0.01], [0.01, 0]].
#      - plane_z_m: the height of the plane the tool moves in, above the base (m).
#    `neucf bringup --calib calib/lab.yaml` then drives a 4 cm square inside the table and checks it.
table_to_base:
  matrix:
  - [0.0, 0.01, 0.085]    # base x (m) = 0.01 * W y (cm) + 0.085
  - [0.01, 0.0, -0.26]    # base y (m) = 0.01 * W x (cm) - 0.26
  plane_z_m: 0.0
  tool_theta_deg: [180.0, 0.0, -90.0]   # tool pointing down
  table_size_cm: [52.0, 47.0]
