#!/usr/bin/env bash
# Create the benchmarks' own environment (benchmarks/.venv) with the anchors and troughscan.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
python3 -m venv "$here/.venv"
"$here/.venv/bin/pip" install -q --upgrade pip
"$here/.venv/bin/pip" install -q open3d libusb-package small_gicp scipy numpy
"$here/.venv/bin/pip" install -q "$here/.."
echo "benchmark environment ready: $here/.venv"
