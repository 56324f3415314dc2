"""``Emulator``: the whole Gen3-lite emulator in one object, for the CLI, tests and ``neucf run``.

    with Emulator(EmulatorConfig(port=0, udp_port=0, scene_port=0, lockstep=True)) as emu:
        url = emu.url   # kortex://admin:admin@127.0.0.1:PORT?udp_port=...
"""
from __future__ import annotations

import logging
from dataclasses import replace
from typing import Optional

from neucf_hw.kortex.server import KortexServer, ServiceTable

from .config import EmulatorConfig
from .core import EmulatorCore
from .dispatcher import EmulatorDispatcher
from .services import (base_service, config_service, configuration, cyclic_service, gripper, protection_zones,
                       sequences, session_service, users)
from .stalls import StallLog

log = logging.getLogger(__name__)


class Emulator:
    def __init__(self, config: Optional[EmulatorConfig] = None) -> None:
        self.config = config or EmulatorConfig()
        self.config.validate()
        self.core = EmulatorCore(self.config)
        table = ServiceTable()
        try:
            self.cyclic = cyclic_service.register(table, self.core)
            for module in (session_service, base_service, config_service, gripper, configuration,
                           protection_zones, sequences, users):
                module.register(table, self.core)
        except ValueError:  # a preloaded entity was refused
            self.core.stop()
            raise
        self.table = table
        self.stall_log = StallLog(self.config.stall_ms / 1e3) if self.config.stall_ms > 0 else None
        self.server = KortexServer(EmulatorDispatcher(table, self.core), self.config.host, self.config.port,
                                   self.config.udp_port, udp_timing=self._udp_timing if self.stall_log else None)
        self._scene_server = None
        self._scene_servicer = None
        self._clock_socket = None  # lockstep: the clock's own socket (scene/clock_socket.py)
        self.scene_port: Optional[int] = None
        self.scene = None

    def _udp_timing(self, arrived: float, received: float, sent: float) -> None:
        self.stall_log.record("udp queue", received - arrived)
        self.stall_log.record("udp serve", sent - received)

    def _physics_batch(self, held: float, steps: int) -> None:
        self.stall_log.record("physics", held, f"{steps} steps")

    def start(self) -> "Emulator":
        """Serve; a port that cannot be bound (OSError naming it) stops whatever had started."""
        if self.stall_log is not None:
            self.stall_log.install_gc_timing()
            self.core.clock.on_batch = self._physics_batch
        self.server.start()
        try:
            self._start_rest()
        except BaseException:
            self.stop()
            raise
        log.info("Gen3-lite emulator ready: %s (%s)", self.url, "lockstep" if self.config.lockstep else "real time")
        return self

    def _start_rest(self) -> None:
        self.core.start()
        if self.config.scene_port is not None:
            from .scene.service import serve_scene

            self.scene = self.core.make_scene()
            self._scene_server, self.scene_port, self._scene_servicer = serve_scene(
                self.core, self.scene, self.config.host, self.config.scene_port, feedback=self.cyclic.feedback)
            if self.config.lockstep:
                from .scene.clock_socket import ClockSocket

                self._clock_socket = ClockSocket(self._scene_servicer.advance, self.config.host)
                self._scene_servicer.clock_port = self._clock_socket.port

    @property
    def port(self) -> int:
        return self.server.tcp_port

    @property
    def udp_port(self) -> Optional[int]:
        return self.server.udp_port

    @property
    def url(self) -> str:
        user, password = next(iter(self.config.credentials.items()))
        query = []
        if self.udp_port is not None:
            query.append(f"udp_port={self.udp_port}")
        q = ("?" + "&".join(query)) if query else ""
        return f"kortex://{user}:{password}@{self.config.host}:{self.port}{q}"

    def stop(self) -> None:
        if self._clock_socket is not None:
            self._clock_socket.stop()
        if self._scene_server is not None:
            self._scene_server.stop(grace=0.5).wait(1.0)
            self._scene_servicer.close()
        self.server.stop()
        self.core.stop()
        if self.stall_log is not None:
            self.stall_log.remove_gc_timing()
            self.stall_log.log_summary()

    def __enter__(self) -> "Emulator":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def loopback_config(**overrides) -> EmulatorConfig:
    """A config on free loopback ports in lockstep: what tests and embedded runs use."""
    base = EmulatorConfig(host="127.0.0.1", port=0, udp_port=0, scene_port=0, lockstep=True)
    return replace(base, **overrides)
