"""Start-up: what a process pays before its first step (benchmarks/startup.py times it).

* jax-md's ``space`` and ``partition`` load without its package's ``__init__`` (energy,
  nn, rigid_body, SciPy), and a jax-md whose modules need that ``__init__`` still loads
  (the whole package, the fallback);
* the compiled allocation gives jax-md's own neighbour list, index for index;
* a first build compiles a handful of programs, not one per eager operation;
* a second ``simulate`` of the same setup compiles nothing;
* a bad command line is answered before JAX is imported;
* the persistent compilation cache: its default folder, its opt-out.
"""
import json
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import isph_jax as ij
from isph_jax import compilation
from isph_jax.domain import Domain
from isph_jax.neighbors import Neighbors


def _python(code: str, env=None, cwd=None) -> str:
    run = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                         text=True, env={**os.environ, **(env or {})}, cwd=cwd, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    return run.stdout.strip().splitlines()[-1]


def test_jax_md_loads_without_its_package_init():
    out = json.loads(_python("""
        import json, sys
        import isph_jax.neighbors
        from isph_jax import jaxmd
        mods = sorted(m for m in sys.modules if m.startswith("jax_md"))
        heavy = [m for m in ("jax_md.energy", "jax_md.nn", "jax_md.rigid_body", "scipy",
                             "e3nn_jax") if m in sys.modules]
        import jax_md
        later = jax_md.energy.__name__  # another submodule, imported on first use
        print(json.dumps({"how": jaxmd.HOW, "mods": mods, "heavy": heavy, "later": later}))
    """))
    assert out["how"] == "bare"
    assert out["heavy"] == []
    assert set(out["mods"]) <= {"jax_md", "jax_md.space", "jax_md.partition", "jax_md.util",
                                "jax_md.dataclasses"}
    assert out["later"] == "jax_md.energy"


def test_a_jax_md_that_needs_its_init_is_loaded_whole(tmp_path):
    # a stand-in release whose space module reads a name only its __init__ defines
    pkg = tmp_path / "jax_md"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("READY = True\nfrom jax_md import space, partition\n")
    (pkg / "space.py").write_text("import jax_md\nassert jax_md.READY\n")
    (pkg / "partition.py").write_text("from jax_md import space\n")
    how = _python("""
        from isph_jax import jaxmd
        print(jaxmd.HOW)
    """, env={"PYTHONPATH": str(tmp_path)})
    assert how == "full"


CASES = [  # periodic, walled, a channel, 3-D; skins
    (True, ((0.0, 0.0), (1.0, 1.0)), 1500, 0.06, 0.0),
    (False, ((-0.1, -0.1), (1.1, 1.1)), 2000, 0.06, 0.005),
    # about 15 s each in the fast tier: the channel and 3-D cases in the full suite only
    pytest.param((True, False), ((0.0, -0.1), (2.0, 1.1)), 2500, 0.06, 0.01,
                 marks=pytest.mark.slow),
    pytest.param(True, ((0.0, 0.0, 0.0), (1.0, 1.0, 1.0)), 1500, 0.2, 0.0,
                 marks=pytest.mark.slow),
]


@pytest.mark.parametrize("periodic, box, n, cutoff, skin", CASES)
def test_compiled_allocation_is_jax_mds_list(periodic, box, n, cutoff, skin):
    lo, hi = (np.asarray(b) for b in box)
    nb = Neighbors(domain=Domain(tuple(lo), tuple(hi), periodic=periodic), cutoff=cutoff,
                   skin=skin)
    x = jnp.asarray(lo + np.random.default_rng(n).uniform(0, 1, (n, lo.size)) * (hi - lo))
    for extra in (0, 3):
        ours = nb.allocate(x, extra_capacity=extra)
        theirs = nb._fns.allocate(nb._rel(x), extra_capacity=extra)
        assert ours.max_occupancy == theirs.max_occupancy
        assert ours.cell_list_capacity == theirs.cell_list_capacity
        np.testing.assert_array_equal(np.asarray(ours.idx), np.asarray(theirs.idx))
        np.testing.assert_array_equal(np.asarray(ours.reference_position),
                                      np.asarray(theirs.reference_position))
        assert not bool(ours.did_buffer_overflow)
        moved = x + 0.3 * cutoff  # and the update afterwards is jax-md's too
        a = jax.jit(nb.update)(ours, moved)
        b = jax.jit(nb.update)(theirs, moved)
        np.testing.assert_array_equal(np.asarray(a.idx), np.asarray(b.idx))


def _compiles(fn):
    """(fn(), number of XLA compilations it made, persistent-cache hits included)."""
    count = [0]

    def listen(name, secs, **kw):
        if name == "/jax/core/compile/backend_compile_duration":
            count[0] += 1

    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        return fn(), count[0]
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)


def test_a_first_build_compiles_a_handful_of_programs():
    # before: 199 compilations (one per eager operation) for the tgv at nx = 50
    _, n = _compiles(lambda: ij.build_scene("tgv", nx=18, t_end=0.05))
    assert n <= 16, n


def test_a_second_simulate_of_a_setup_compiles_nothing():
    setup, _ = ij.build_scene("tgv", nx=16, t_end=0.05)
    first, n1 = _compiles(lambda: ij.simulate(setup))
    second, n2 = _compiles(lambda: ij.simulate(setup))
    assert n1 > 0 and n2 == 0 and second.compile_s == 0.0
    np.testing.assert_array_equal(np.asarray(first.state.x), np.asarray(second.state.x))


def test_a_shorter_last_chunk_reuses_the_chunk_program():
    # 7 steps in chunks of 3: 3 + 3 + 1.  The last chunk runs the same program with one
    # active step (before, a second program of length 1 compiled the whole step again):
    # the run compiles what a run of 6 steps does, and its steps are those of a run in
    # chunks of 1 (the same state to the bit, the same per-step history).
    setup, _ = ij.build_scene("tgv", nx=16, t_end=0.05)
    six, n6 = _compiles(lambda: ij.simulate(setup, n_steps=6, save_every=3))
    seven, n7 = _compiles(lambda: ij.simulate(setup, n_steps=7, save_every=3))
    ones = ij.simulate(setup, n_steps=7, save_every=1)
    assert n6 > 0 and n7 == 0 and seven.compile_s == 0.0
    assert int(seven.state.step) == 7
    assert all(len(v) == 8 for v in seven.history.values()), seven.history
    np.testing.assert_array_equal(np.asarray(seven.state.x), np.asarray(ones.state.x))
    assert set(seven.history) == set(ones.history)
    for k, v in ones.history.items():
        np.testing.assert_array_equal(seven.history[k], v, err_msg=k)


def test_a_second_call_of_a_scene_function_compiles_nothing():
    # a finite difference evaluates fn at two settings of the same shapes: before,
    # every eager call traced the run's scan anew and compiled it again
    fn, theta0 = ij.scene_function("tgv", wrt=("phases.0.mu",), n_steps=2, nx=16)
    (a, _), n1 = _compiles(lambda: fn({"phases.0.mu": theta0["phases.0.mu"] * 1.01}))
    (b, _), n2 = _compiles(lambda: fn({"phases.0.mu": theta0["phases.0.mu"] * 0.99}))
    assert n1 > 0 and n2 == 0
    assert not np.array_equal(np.asarray(a.v), np.asarray(b.v))


@pytest.mark.parametrize("argv, word", [
    (["run", "tgv", "--set", "nx=3"], "nx:"),
    (["run", "tgv", "--set", "bogus=1"], "bogus:"),
    (["run", "nope"], "scene:"),
    (["run", "tgv", "--checkpoint-every", "0"], "--checkpoint-every:"),
])
def test_bad_input_is_answered_before_jax_is_imported(argv, word, tmp_path):
    out = json.loads(_python(f"""
        import json, sys
        from isph_jax import cli
        rc = cli.main({argv + ["--out", str(tmp_path / "run")]!r})
        print(json.dumps({{"rc": rc, "jax": [m for m in ("jax", "jax_md", "h5py",
                                                        "matplotlib") if m in sys.modules]}}))
    """))
    assert out == {"rc": 2, "jax": []}


def test_an_occupied_folder_is_refused_before_jax_is_imported(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    out = _python(f"""
        import sys
        from isph_jax import cli
        rc = cli.main(["run", "tgv", "--out", {str(tmp_path)!r}])
        print(rc, "jax" in sys.modules)
    """)
    assert out == "2 False"


def test_persistent_cache_default_folder_and_opt_out(tmp_path):
    env = {"JAX_COMPILATION_CACHE_DIR": "", "XDG_CACHE_HOME": str(tmp_path)}
    code = "from isph_jax import compilation; print(compilation.cache_dir())"
    assert _python(code, env=env) == str(tmp_path / "isph_jax" / "xla")
    assert _python(code, env={**env, compilation.CACHE_ENV: "off"}) == "None"
    assert _python(code, env={**env, compilation.CACHE_ENV: str(tmp_path / "c")}) == \
        str(tmp_path / "c")
    mine = str(tmp_path / "mine")  # a folder set for JAX itself is left as it is
    assert _python(code, env={"JAX_COMPILATION_CACHE_DIR": mine}) == mine


def test_resume_of_a_folder_without_a_run_is_answered_before_jax_is_imported(tmp_path):
    (tmp_path / "empty").mkdir()
    for folder in (tmp_path / "empty", tmp_path / "missing"):
        out = _python(f"""
            import sys
            from isph_jax import cli
            rc = cli.main(["resume", {str(folder)!r}])
            print(rc, "jax" in sys.modules)
        """)
        assert out == "2 False"
