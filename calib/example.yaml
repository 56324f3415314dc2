# neucf-hw camera calibration: pixel -> table frame W (cm).
# Corner order: bottom-right (W origin), bottom-left, top-left[, top-right].
version: 1
name: example
created: '2026-12-13T00:35:05+00:00'
source: 'render: kortex_emulator.scene.render.CameraModel() (default camera, 1 m overhead,
  f=1400 px)'
resolution: [1920, 1080]
table_size_cm: [52.0, 47.0]
corner_order: [bottom_right, bottom_left, top_left, top_right]
corners_px:
- [1323.5008, 868.485]
- [595.5015, 868.5071]
- [595.5008, 210.5036]
- [1323.495, 210.4981]
model: homography
affine:
- [-0.07142863633654374, 7.351237160940565e-08, 94.53579622360802]
- [-2.1650426584875394e-06, -0.07142819011450136, 62.03718028552737]
homography:
- [-0.07142783796863074, 6.354924380968528e-07, 94.53425151172303]
- [-2.1650030638437785e-06, -0.07142688382434553, 62.03604573966009]
- [-3.453084740904432e-08, 1.0807360309959793e-08, 1.0]
residuals_cm: {affine_max: 1.0048591735576161e-14, affine_fourth_corner: 0.0012380357976050829,
  homography_max: 7.105427357601002e-15}
ball_diameter_cm: 7.5
camera:
  focal_px: 1400.0
  center_cm: [26.004999814916037, 23.498078792974777, 100.00058456701659]
table_to_base:
  # kortex_emulator's default placement: W +y along base +x, bottom edge 8.5 cm in front of the
  # base, table centre line on the base x axis, tool plane at the base's height
  matrix:
  - [0.0, 0.01, 0.085]
  - [0.01, 0.0, -0.26]
  plane_z_m: 0.0
