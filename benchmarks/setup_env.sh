#!/usr/bin/env bash
# Create the benchmarks' own environment (benchmarks/.venv) with the anchors and troughscan.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
python3 -m venv "$here/.venv"
"$here/.venv/bin/pip" install -q --upgrade pip
"$here/.venv/bin/pip" install -q open3d libusb-package small_gicp scipy numpy scikit-learn py4dgeo "dask[distributed]"
"$here/.venv/bin/pip" install -q "$here/.."
# NREL SolTrace's core (coretrace, BSD-3) from its public source, for the SolTrace comparisons (needs g++, git)
"$here/.venv/bin/python" -c "import sys; sys.path.insert(0, sys.argv[1]); import _soltrace; print('SolTrace built in', _soltrace.build())" "$here"
echo "benchmark environment ready: $here/.venv"
