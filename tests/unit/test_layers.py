"""The package imports only downward (ARCHITECTURE.md): every ``import`` of a package
module, at module level or inside a function, names a module of the same or a lower
layer, every module has a layer, and the import graph has no circle."""
import ast
import pathlib

import pytest

PKG = pathlib.Path(__file__).resolve().parents[2] / "isph_jax"

# the layers of ARCHITECTURE.md, lowest first; a name ending in "." covers a subpackage
LAYERS = (
    ("base", {"_version", "lazy", "compilation", "jaxmd", "params", "measures"}),
    ("core", {"state", "kernels", "domain", "neighbors", "operators", "linalg",
              "preconditioners", "surrogate", "sdf", "walls"}),
    ("stages", {"stages", "stages."}),
    ("case", {"options", "case", "paths"}),
    ("build", {"schemes", "metrics", "markers", "layout", "timestep", "setup"}),
    ("run", {"errors", "run", "differentiable", "runfolder", "files", "xdmf", "io", "checkpoint"}),
    ("app", {"config", "scenes", "scenes.", "targets", "api", "plots", "cli", ""}),
)


def _modules():
    out = {}
    for path in sorted(PKG.rglob("*.py")):
        rel = path.relative_to(PKG).with_suffix("")
        parts = list(rel.parts)
        is_pkg = parts[-1] == "__init__"
        if is_pkg:
            parts = parts[:-1]
        out[".".join(parts)] = (path, is_pkg)
    return out


MODULES = _modules()


def layer_of(name: str) -> int:
    for rank, (_, names) in enumerate(LAYERS):
        if name in names or any(n.endswith(".") and name.startswith(n) for n in names):
            return rank
    raise KeyError(name)


def _imports(name: str):
    """(target module, line) for every package import in module ``name``."""
    path, is_pkg = MODULES[name]
    pkg = name.split(".") if is_pkg else name.split(".")[:-1]
    return _imports_in(path.read_text(), [p for p in pkg if p])


def _imports_in(source: str, pkg: list):
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg[:len(pkg) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            elif (node.module or "").split(".")[0] == "isph_jax":
                mod = node.module[len("isph_jax."):] if "." in node.module else ""
            else:
                continue
            for alias in node.names:
                sub = f"{mod}.{alias.name}" if mod else alias.name
                yield (sub if sub in MODULES else mod), node.lineno
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "isph_jax":
                    yield alias.name[len("isph_jax."):] if "." in alias.name else "", node.lineno


def test_every_module_has_a_layer():
    missing = [m for m in MODULES if not _has_layer(m)]
    assert not missing, f"modules without a layer in ARCHITECTURE.md / LAYERS: {missing}"


def _has_layer(m):
    try:
        layer_of(m)
        return True
    except KeyError:
        return False


@pytest.mark.parametrize("name", sorted(MODULES))
def test_imports_point_down(name):
    up = [(t, line, LAYERS[layer_of(t)][0]) for t, line in _imports(name)
          if t in MODULES and t != name and layer_of(t) > layer_of(name)]
    assert not up, (f"isph_jax.{name} ({LAYERS[layer_of(name)][0]}) imports from a higher "
                    f"layer: {up}")


def test_no_import_circle():
    graph = {m: {t for t, _ in _imports(m) if t in MODULES and t != m and t != ""}
             for m in MODULES}
    state, path = {}, []

    def visit(m):
        state[m] = "open"
        path.append(m)
        for t in sorted(graph[m]):
            if state.get(t) == "open":
                raise AssertionError("import circle: " + " -> ".join(path[path.index(t):] + [t]))
            if t not in state:
                visit(t)
        path.pop()
        state[m] = "done"

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_the_checker_sees_an_upward_import():
    """An import inside a function, relative to a parent package or absolute, is found
    and ranked: a stage reaching up to the runner or the app fails the rule."""
    src = ("import numpy\n"
           "def f():\n    from ..api import run_scene\n    from ..run import simulate\n"
           "def g():\n    import isph_jax.cli\n    from . import chain\n")
    found = sorted(t for t, _ in _imports_in(src, ["stages"]))
    assert found == ["api", "cli", "run", "stages.chain"]
    up = [t for t in found if layer_of(t) > layer_of("stages.shifting")]
    assert up == ["api", "cli", "run"]
