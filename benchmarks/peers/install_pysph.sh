#!/usr/bin/env bash
# Install PySPH 1.0b2 into its own virtual environment (never the project's).
# Usage: benchmarks/peers/install_pysph.sh [VENV_DIR]   (default: ~/.cache/isph_jax_peers/pysph)
set -euo pipefail
VENV="${1:-${HOME}/.cache/isph_jax_peers/pysph}"
if [ -x "${VENV}/bin/python" ] && "${VENV}/bin/python" -c "import pysph" 2>/dev/null; then
  echo "PySPH already installed in ${VENV}"; exit 0
fi
python3 -m venv "${VENV}"
"${VENV}/bin/pip" install -q --upgrade pip setuptools wheel
"${VENV}/bin/pip" install -q numpy cython mako compyle beaker pytools cyarray scipy matplotlib mpi4py mpich
"${VENV}/bin/pip" install -q --no-build-isolation pysph==1.0b2
"${VENV}/bin/python" -c "import pysph; print('pysph', pysph.__version__)"
