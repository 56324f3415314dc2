# kortex-emulator --config: the table placed 3 cm and 4 degrees away from calib/example.yaml's belief
# (the nominal placement), to try neucf calibrate-arm (README, "Calibrating the table to the arm").
# The true W (cm) -> base (m) map: the nominal one turned 4 degrees about the table centre and shifted
# (1.8, 2.4) cm in the base frame; the tool carries its calibration cap (marker).
table_to_base:
  - [-0.000697564737441, 0.0099756405026, 0.121709131362]
  - [0.0099756405026, 0.000697564737441, -0.251759424397]
plane_z_m: 0.0
marker: {enabled: true}
