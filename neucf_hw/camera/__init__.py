"""Camera side: frame sources -> calibration (pixel -> table cm) -> detection -> tracking -> gRPC.

Modules: ``sources`` (open_source by URL), ``calibration`` (affine/homography, calib files),
``corners`` (automatic table corners), ``detect``, ``tracking``, ``pipeline`` (in-process),
``service`` (gRPC server and BeaconStreamClient), ``cli``. Nothing is imported here, so the pure
modules (calibration, detect, tracking) can be used without pulling in gRPC.
"""
