"""Kortex services of the emulator: Session, Base (actions, motion, measurements; the gripper,
protection zones, sequences and user profiles in their own modules, with the ConfigurationChange
topic in ``configuration``), BaseCyclic, ControlConfig, DeviceManager, DeviceConfig.

Each module has ``register(table, core)``, adding its handlers to the ServiceTable.
"""
