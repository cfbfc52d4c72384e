#!/usr/bin/env bash
# Install JAX-SPH 0.1.0 into its own virtual environment (never the project's).
# Its main.py and cases/ are not in the PyPI files: pass a checkout of its public
# repository at tag v0.1.0 to run_jaxsph.py (it is never committed here).
# Usage: benchmarks/peers/install_jaxsph.sh [VENV_DIR]   (default: ~/.cache/isph_jax_peers/jaxsph)
set -euo pipefail
VENV="${1:-${HOME}/.cache/isph_jax_peers/jaxsph}"
if [ -x "${VENV}/bin/python" ] && "${VENV}/bin/python" -c "import jax_sph" 2>/dev/null; then
  echo "JAX-SPH already installed in ${VENV}"; exit 0
fi
python3 -m venv "${VENV}"
"${VENV}/bin/pip" install -q --upgrade pip
# jax-sph 0.1.0 declares Requires-Python <=3.11, which pip reads as excluding 3.11.x
"${VENV}/bin/pip" install -q --no-deps --ignore-requires-python jax-sph==0.1.0
"${VENV}/bin/pip" install -q "jax[cpu]==0.4.29" jaxlib==0.4.29 absl-py h5py jraph matscipy omegaconf pandas "pyvista>=0.42.2"
"${VENV}/bin/python" -c "import jax_sph, jax; print('jax_sph ok, jax', jax.__version__)"
