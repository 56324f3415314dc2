"""The Gen3-lite's motion limits as this project uses them, defined once.

Pure data: the driver, the controllers and the emulator all take these numbers from here.
"""
from __future__ import annotations

SPEED_LIMIT_CM_S = 25.0  # tool linear speed: the paper's Gen3-lite maximum (25 cm/s)
SPEED_LIMIT_M_S = SPEED_LIMIT_CM_S / 100.0
# Cartesian (tool) linear acceleration the arm follows twists with; the emulator uses it, and the
# driver's command monitor keeps a velocity stream inside it
CARTESIAN_ACCEL_CM_S2 = 50.0
CARTESIAN_ACCEL_M_S2 = CARTESIAN_ACCEL_CM_S2 / 100.0
# high-level commands are handled every 25 ms on the arm (40 Hz)
HIGH_LEVEL_PERIOD_S = 0.025
