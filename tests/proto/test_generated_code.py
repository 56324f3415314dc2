"""The checked-in neucf_hw/pb/ modules are what tools/gen_proto.py makes from proto/ now."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def _gen_proto():
    spec = importlib.util.spec_from_file_location("gen_proto", REPO / "tools" / "gen_proto.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_generated_code_is_not_stale():
    pytest.importorskip("grpc_tools", reason="grpcio-tools (dev dependency) is not installed")
    stale = _gen_proto().check()
    assert stale == [], f"stale generated code, run tools/gen_proto.py: {stale}"


def test_every_proto_has_a_generated_module():
    protos = {p.stem for p in (REPO / "proto").glob("*.proto")}
    modules = {p.name[: -len("_pb2.py")] for p in (REPO / "neucf_hw" / "pb").glob("*_pb2.py")}
    assert protos and protos <= modules, f"no generated module for {sorted(protos - modules)}"
