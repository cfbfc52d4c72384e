import os
import tempfile

import jax

# The unit tests compare against round-off-level references: run them in float64.
jax.config.update("jax_enable_x64", True)

# One persistent compilation cache per test run, shared by the xdist workers and by the
# processes the tests start (the CLI, notebook kernels, which read the variable): many
# tests build the same scene at the same size, each build a new closure that the
# in-memory jit cache misses.  A cached executable is the one XLA would compile again,
# so no result changes; the folder is new for every run (xdist's run id), so no run
# reads another's.
_run = os.environ.get("PYTEST_XDIST_TESTRUNUID")
_dir = (os.path.join(tempfile.gettempdir(), f"isph_jax_jit_{_run}") if _run
        else os.environ.get("JAX_COMPILATION_CACHE_DIR") or tempfile.mkdtemp(prefix="isph_jax_jit_"))
os.environ["JAX_COMPILATION_CACHE_DIR"] = _dir
jax.config.update("jax_compilation_cache_dir", _dir)
