"""Fixtures the emulator service tests share: an emulator on free loopback ports, and a raw Kortex client."""
from __future__ import annotations

import pytest

from emu_client import Client
from kortex_emulator.emulator import Emulator, loopback_config


@pytest.fixture
def emu():
    with Emulator(loopback_config(scene_port=None)) as e:
        yield e


@pytest.fixture
def client(emu):
    c = Client(emu)
    yield c
    c.close()
