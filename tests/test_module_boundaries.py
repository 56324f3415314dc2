"""The architecture's boundaries, read from every import (at any depth, relative ones resolved):

- the emulator imports nothing of the controller, camera, experiments, driver or tools: only the
  wire layer, the generated protocol code and a few shared leaves (geometry, data files, the frame
  ring and clock wire formats, how gRPC servers bind);
- pure computation (the NeuCF model, the baseline, the metrics, the geometry, the calibration
  maths) knows no sockets, devices, processes or the packages that have them.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

EMULATOR_MAY_IMPORT = ("neucf_hw.kortex", "neucf_hw.pb", "neucf_hw.geometry", "neucf_hw.datafile",
                       "neucf_hw.frame_ring", "neucf_hw.clock_wire", "neucf_hw.grpc_server")
PURE = ("neucf_hw/neucf", "neucf_hw/baseline", "neucf_hw/experiments/metrics.py", "neucf_hw/geometry.py",
        "neucf_hw/camera/arm_fit.py", "neucf_hw/camera/calibration.py", "neucf_hw/control.py")
PURE_MUST_NOT_IMPORT = ("socket", "socketserver", "selectors", "ssl", "http", "urllib", "subprocess",
                        "multiprocessing", "grpc", "serial", "ray", "neucf_hw.kortex", "neucf_hw.arm",
                        "neucf_hw.camera.sources", "neucf_hw.camera.service", "neucf_hw.experiments.world",
                        "neucf_hw.view", "neucf_hw.cli", "kortex_emulator")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path: Path) -> set[str]:
    """Every module ``path`` imports, anywhere in it (inside functions too), as absolute names."""
    package = module_name(path) if path.name == "__init__.py" else module_name(path).rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            found.update(f"{base}.{alias.name}" for alias in node.names)  # a name or a submodule
            found.add(base)
    return found


def within(name: str, prefixes: tuple[str, ...]) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def files(*roots: str) -> list[Path]:
    out: list[Path] = []
    for root in roots:
        p = REPO / root
        out.extend(sorted(p.rglob("*.py")) if p.is_dir() else [p])
    return out


def test_the_import_reader_sees_relative_nested_and_from_package_imports() -> None:
    assert "neucf_hw.neucf.fields" in imports_of(REPO / "neucf_hw" / "neucf" / "architecture.py")  # from .fields
    assert "kortex_emulator.robot.arm" in imports_of(REPO / "kortex_emulator" / "core.py")  # inside a function
    assert "neucf_hw.clock_wire" in imports_of(REPO / "kortex_emulator" / "scene" / "clock_socket.py")
    assert within("neucf_hw.camera.sources.open_source", PURE_MUST_NOT_IMPORT)


@pytest.mark.parametrize("path", files("kortex_emulator"), ids=lambda p: str(p.relative_to(REPO)))
def test_the_emulator_imports_only_the_wire_layer_and_shared_leaves(path: Path) -> None:
    ours = {n for n in imports_of(path) if within(n, ("neucf_hw",)) and n != "neucf_hw"}
    assert {n for n in ours if not within(n, EMULATOR_MAY_IMPORT)} == set()


@pytest.mark.parametrize("path", files(*PURE), ids=lambda p: str(p.relative_to(REPO)))
def test_pure_computation_knows_no_sockets_or_devices(path: Path) -> None:
    assert {n for n in imports_of(path) if within(n, PURE_MUST_NOT_IMPORT)} == set()
