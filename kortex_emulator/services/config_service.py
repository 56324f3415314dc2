"""ControlConfig limits (hard and soft), DeviceManager.ReadAllDevices, a little DeviceConfig.

The hard limits are the emulated arm's: the linear twist limit is the configured speed limit
(default 0.25 m/s). ``SetTwistLinearSoftLimit`` may lower the limit the arm applies, never
raise it above the hard limit (VALUE_IS_ABOVE_MAXIMUM).
"""
from __future__ import annotations

import math

from neucf_hw.kortex.errors import KortexError
from neucf_hw.kortex.ids import uid
from neucf_hw.kortex.server import ServiceTable
from neucf_hw.pb import Common_pb2, ControlConfig_pb2, DeviceConfig_pb2, DeviceManager_pb2, Errors_pb2

from ..core import EmulatorCore

# Device ids as a client routes to them (frame_info bits 23-16): base 1, actuators 2-7, and the
# interconnect (the Gen3-lite's interface module, INTERFACE_MODULE_TYPE_L31, which carries the
# gripper) 8 (inferred: a Gen3 numbers its interconnect after the last actuator).
INTERCONNECT_ID = 8
DEVICES = ([(Common_pb2.BASE, 1)] + [(Common_pb2.SMALL_ACTUATOR, 2 + i) for i in range(6)]
           + [(Common_pb2.INTERCONNECT, INTERCONNECT_ID)])
MODEL_NUMBERS = {Common_pb2.BASE: "EMU-L31-BASE", Common_pb2.SMALL_ACTUATOR: "EMU-L31-ACT",
                 Common_pb2.INTERCONNECT: "EMU-L31-IFM"}


class ConfigService:
    def __init__(self, core: EmulatorCore) -> None:
        self.core = core
        self.arm = core.arm

    def _limits(self, linear: float) -> ControlConfig_pb2.KinematicLimits:
        out = ControlConfig_pb2.KinematicLimits()
        out.twist_linear = float(linear)
        out.twist_angular = float(self.arm.config.angular_speed_limit)
        out.joint_speed_limits.extend(float(v) for v in self.arm.joint_speed_limits_deg_s)
        out.joint_acceleration_limits.extend(float(v) for v in self.arm.joint_accel_limits_deg_s2)
        return out

    def hard_limits(self, conn, msg):
        return self._limits(self.core.config.speed_limit)

    def soft_limits(self, conn, msg):
        mode = msg.parse(ControlConfig_pb2.ControlModeInformation).control_mode
        out = self._limits(self.core.soft_twist_linear)
        out.control_mode = mode
        return out

    def all_soft_limits(self, conn, msg):
        out = ControlConfig_pb2.KinematicLimitsList()
        out.kinematic_limits_list.append(self._limits(self.core.soft_twist_linear))
        return out

    def set_twist_linear_soft_limit(self, conn, msg):
        req = msg.parse(ControlConfig_pb2.TwistLinearSoftLimit)
        value = req.twist_linear_soft_limit
        hard = self.core.config.speed_limit
        if not math.isfinite(value) or value <= 0:
            raise KortexError(f"soft linear limit {value} m/s must be positive", Errors_pb2.ERROR_DEVICE,
                              Errors_pb2.VALUE_IS_BELOW_MINIMUM)
        if value > hard + 1e-6:
            raise KortexError(f"soft linear limit {value:.3f} m/s is above the hard limit {hard:.3f} m/s",
                              Errors_pb2.ERROR_DEVICE, Errors_pb2.VALUE_IS_ABOVE_MAXIMUM)
        with self.core.lock:
            self.core.soft_twist_linear = float(value)
            self.arm.set_speed_limit(float(value))
        return Common_pb2.Empty()

    def read_all_devices(self, conn, msg):
        out = DeviceManager_pb2.DeviceHandles()
        for order, (kind, identifier) in enumerate(DEVICES):
            out.device_handle.add(device_type=kind, device_identifier=identifier, order=order)
        return out

    def _device(self, msg) -> int:
        device = msg.header.device_id
        if device not in (0,) + tuple(i for _, i in DEVICES):
            raise KortexError(f"no device with id {device}", Errors_pb2.ERROR_DEVICE, Errors_pb2.INVALID_DEVICE)
        return device

    def device_type(self, conn, msg):
        device = self._device(msg)
        kind = dict((i, k) for k, i in DEVICES).get(device, Common_pb2.BASE)
        return DeviceConfig_pb2.DeviceType(device_type=kind)

    def firmware_version(self, conn, msg):
        self._device(msg)
        return DeviceConfig_pb2.FirmwareVersion(firmware_version=(2 << 24) | (3 << 16) | 4)

    def bootloader_version(self, conn, msg):
        self._device(msg)
        return DeviceConfig_pb2.BootloaderVersion(bootloader_version=(1 << 24) | (2 << 16))

    def model_number(self, conn, msg):
        kind = dict((i, k) for k, i in DEVICES).get(self._device(msg), Common_pb2.BASE)
        return DeviceConfig_pb2.ModelNumber(model_number=MODEL_NUMBERS[kind])

    def part_number(self, conn, msg):
        device = self._device(msg)
        return DeviceConfig_pb2.PartNumber(part_number=f"EMU-{device:04d}")

    def serial_number(self, conn, msg):
        device = self._device(msg)
        return DeviceConfig_pb2.SerialNumber(serial_number=f"EMU{device:08d}")

    def mac_address(self, conn, msg):
        device = self._device(msg)
        return DeviceConfig_pb2.MACAddress(mac_address=bytes([0x02, 0x4B, 0x45, 0x4D, 0x55, device & 0xFF]))

    def part_number_revision(self, conn, msg):
        self._device(msg)
        return DeviceConfig_pb2.PartNumberRevision(part_number_revision="A")


def register(table: ServiceTable, core: EmulatorCore) -> None:
    s = ConfigService(core)
    routes = {
        "ControlConfig.GetKinematicHardLimits": s.hard_limits,
        "ControlConfig.GetKinematicSoftLimits": s.soft_limits,
        "ControlConfig.GetAllKinematicSoftLimits": s.all_soft_limits,
        "ControlConfig.SetTwistLinearSoftLimit": s.set_twist_linear_soft_limit,
        "DeviceManager.ReadAllDevices": s.read_all_devices,
        "DeviceConfig.GetDeviceType": s.device_type,
        "DeviceConfig.GetFirmwareVersion": s.firmware_version,
        "DeviceConfig.GetBootloaderVersion": s.bootloader_version,
        "DeviceConfig.GetModelNumber": s.model_number,
        "DeviceConfig.GetPartNumber": s.part_number,
        "DeviceConfig.GetSerialNumber": s.serial_number,
        "DeviceConfig.GetMACAddress": s.mac_address,
        "DeviceConfig.GetPartNumberRevision": s.part_number_revision,
    }
    for name, handler in routes.items():
        table.register(uid(name), handler)
