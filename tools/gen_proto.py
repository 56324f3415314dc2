#!/usr/bin/env python3
"""Regenerate the Python protobuf/gRPC code in neucf_hw/pb/ from proto/*.proto.

    python tools/gen_proto.py            # write neucf_hw/pb/
    python tools/gen_proto.py --check    # exit 1 if the checked-in code is stale

protoc writes flat imports (``import Common_pb2``); we rewrite them to package-relative ones
so the generated modules live inside ``neucf_hw.pb`` without touching sys.path. gRPC stubs are
generated only for our own services (files named ``neucf_*.proto``); the Kortex services are
not gRPC and are served by neucf_hw.kortex.
"""
from __future__ import annotations

import argparse
import filecmp
import re
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROTO_DIR = ROOT / "proto"
OUT_DIR = ROOT / "neucf_hw" / "pb"
_IMPORT = re.compile(r"^import (\w+_pb2)( as \w+)?$", re.MULTILINE)
_STAR_IMPORT = re.compile(r"^from (\w+_pb2) import \*$", re.MULTILINE)


def generate(out: Path) -> list[Path]:
    from grpc_tools import protoc  # dev/test dependency only
    import grpc_tools

    include = str(Path(grpc_tools.__file__).parent / "_proto")
    out.mkdir(parents=True, exist_ok=True)
    protos = sorted(PROTO_DIR.glob("*.proto"))
    for proto in protos:
        args = ["protoc", f"-I{PROTO_DIR}", f"-I{include}", f"--python_out={out}"]
        if proto.name.startswith("neucf_"):
            args.append(f"--grpc_python_out={out}")
        args.append(str(proto))
        if protoc.main(args) != 0:
            raise SystemExit(f"protoc failed on {proto.name}")
    written = sorted(out.glob("*_pb2*.py"))
    for path in written:
        text = path.read_text()
        text = _IMPORT.sub(lambda m: f"from . import {m.group(1)}{m.group(2) or ''}", text)
        text = _STAR_IMPORT.sub(lambda m: f"from .{m.group(1)} import *", text)
        path.write_text(text)
    (out / "__init__.py").write_text(
        '"""Generated from proto/ by tools/gen_proto.py. Do not edit."""\n'
    )
    return written


def check() -> list[str]:
    """Return the names of generated files that differ from a fresh generation."""
    with tempfile.TemporaryDirectory() as tmp:
        fresh = Path(tmp)
        generate(fresh)
        names = {p.name for p in fresh.glob("*.py")} | {p.name for p in OUT_DIR.glob("*.py")}
        stale = []
        for name in sorted(names):
            a, b = fresh / name, OUT_DIR / name
            if not (a.exists() and b.exists() and filecmp.cmp(a, b, shallow=False)):
                stale.append(name)
        return stale


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="fail if neucf_hw/pb is stale")
    args = parser.parse_args()
    if args.check:
        stale = check()
        if stale:
            print("stale generated code (run tools/gen_proto.py):", ", ".join(stale))
            return 1
        print("generated code is up to date")
        return 0
    for path in generate(OUT_DIR):
        print("wrote", path.relative_to(ROOT))
    return 0


if __name__ == "__main__":
    sys.exit(main())
