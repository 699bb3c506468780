#!/usr/bin/env python3
"""Generates relight_client/relight_pb2.py and relight_pb2_grpc.py from relight.proto.

Runs grpc_tools.protoc (PyPI grpcio-tools; Debian's python3-grpc-tools is too old) with the proto
root ../../proto, or $RELIGHT_PROTO_DIR, as the include path, so the descriptor keeps its name
"relight/v1/relight.proto"; the generated absolute import is made package-relative.

    python generate_stubs.py [--proto-dir=DIR]
"""
import os
import pathlib
import sys
import tempfile

HERE = pathlib.Path(__file__).resolve().parent
PACKAGE = HERE / "relight_client"
PROTO = "relight/v1/relight.proto"


def proto_dir(explicit=None):
    for candidate in (explicit, os.environ.get("RELIGHT_PROTO_DIR"), HERE.parent.parent / "proto"):
        if candidate and (pathlib.Path(candidate) / PROTO).is_file():
            return pathlib.Path(candidate)
    raise SystemExit(
        f"generate_stubs: {PROTO} not found under ../../proto; set RELIGHT_PROTO_DIR")


def generate(explicit_dir=None):
    from grpc_tools import protoc  # imported late: only building needs grpcio-tools

    root = proto_dir(explicit_dir)
    builtin = pathlib.Path(protoc.__file__).parent / "_proto"  # google/protobuf/*.proto
    with tempfile.TemporaryDirectory() as out:
        rc = protoc.main([
            "grpc_tools.protoc", f"-I{root}", f"-I{builtin}", f"--python_out={out}",
            f"--grpc_python_out={out}", str(root / PROTO)
        ])
        if rc != 0:
            raise SystemExit(f"generate_stubs: protoc failed on {root / PROTO} (exit {rc})")
        gen = pathlib.Path(out) / "relight" / "v1"
        (PACKAGE / "relight_pb2.py").write_text((gen / "relight_pb2.py").read_text())
        grpc_src = (gen / "relight_pb2_grpc.py").read_text()
        grpc_src = grpc_src.replace("from relight.v1 import relight_pb2",
                                    "from . import relight_pb2")
        (PACKAGE / "relight_pb2_grpc.py").write_text(grpc_src)
    return PACKAGE


if __name__ == "__main__":
    arg = next((a.split("=", 1)[1] for a in sys.argv[1:] if a.startswith("--proto-dir=")), None)
    print(f"generated stubs in {generate(arg)}")
