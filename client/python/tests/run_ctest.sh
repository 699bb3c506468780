#!/usr/bin/env bash
# ctest entry of the Python client (tests/integration/CMakeLists.txt): makes the virtual
# environment VENV (PyPI grpcio + grpcio-tools + numpy; Debian's python3-grpc-tools is too old),
# generates the stubs, pip-installs relight_client into it, then runs test_client.py against a
# relightd that the script starts itself.
#   run_ctest.sh VENV RELIGHTD RELIGHT_CLI
# Exit 77 (ctest SKIP_RETURN_CODE) when the venv cannot be made because PyPI is unreachable.
set -euo pipefail
venv=$(realpath -m "$1") relightd=$(realpath "$2") cli=$(realpath "$3")
here=$(cd "$(dirname "$0")/.." && pwd)
skip() { echo "SKIP: $*" >&2; exit 77; }

if ! "$venv/bin/python" -c "import grpc, grpc_tools, numpy, wheel" 2>/dev/null; then
  index=${PIP_INDEX_URL:-https://pypi.org/simple}
  python3 -c "import sys, urllib.request; urllib.request.urlopen(sys.argv[1].rstrip('/') + '/grpcio/', timeout=15)" \
    "$index" 2>/dev/null || skip "the package index $index is unreachable: cannot install grpcio, grpcio-tools, numpy"
  python3 -m venv "$venv" || skip "python3 -m venv failed (python3-venv missing?)"
  echo "installing grpcio grpcio-tools numpy into $venv (once, about a minute)" >&2
  timeout 600 "$venv/bin/pip" install -q --disable-pip-version-check grpcio grpcio-tools numpy "setuptools>=61" wheel
fi
# Stubs from proto/ and an installed package (proves it is pip-installable), built in a copy so
# that parallel test runs of several build directories never share generated files.
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cp -r "$here/pyproject.toml" "$here/setup.py" "$here/generate_stubs.py" "$here/README.md" \
  "$here/relight_client" "$work/"
rm -f "$work"/relight_client/relight_pb2*.py
export RELIGHT_PROTO_DIR="$here/../../proto"
"$venv/bin/pip" install -q --disable-pip-version-check --no-deps --no-build-isolation \
  --force-reinstall "$work" >/dev/null
cd "$work"/..  # import the installed package, not the source tree
"$venv/bin/python" "$here/tests/test_client.py" --relightd="$relightd" --cli="$cli"
