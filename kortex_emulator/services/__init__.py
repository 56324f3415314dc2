"""Kortex services of the emulator: Session, Base, BaseCyclic, ControlConfig, DeviceManager, DeviceConfig.

Each module has ``register(table, core)``, adding its handlers to the ServiceTable.
"""
