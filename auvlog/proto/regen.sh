#!/usr/bin/env bash
# Regenerate auvlog/proto/auvlog_pb2.py from auvlog/proto/auvlog.proto.
#
# The generated module's runtime check asks for protobuf >= the gencode version, so the
# generator is pinned: grpcio-tools 1.66.2 bundles protoc 27.2 -> gencode 5.27.2, which
# imports with every protobuf runtime >= 5.27.2 (pyproject says protobuf>=5.27).
# It is a dev-only tool; install it without its deps so it does not downgrade protobuf:
#     .venv/bin/pip install --no-deps grpcio-tools==1.66.2
# Usage: auvlog/proto/regen.sh [OUT_DIR]   (default: auvlog/proto, i.e. in place)
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
ROOT="$(cd "$HERE/../.." && pwd)"
PY="${PYTHON:-$ROOT/.venv/bin/python}"
OUT="${1:-$HERE}"
mkdir -p "$OUT"
# -I is this folder, so the file registers as "auvlog.proto" in the descriptor pool.
"$PY" -m grpc_tools.protoc -I "$HERE" --python_out="$OUT" "$HERE/auvlog.proto"
echo "wrote $OUT/auvlog_pb2.py"
