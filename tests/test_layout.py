"""The package's layout: what may import what, old module paths, file sizes.

The rules: ``divergences/`` is pure math (jax, chex, numpy); the shared core (``ppo/``,
``penalties/``, ``runs/``, ``analysis/``) imports no backend; no backend package imports
another; module-level imports form no circle.
"""

import ast
import os
import subprocess
import sys

import pytest

ROOT = os.path.join(os.path.dirname(__file__), "..")
PACKAGE = os.path.join(ROOT, "cimppo_jax")
BACKENDS = ("cimppo_jax.brax", "cimppo_jax.gym", "cimppo_jax.envpool")
MAX_LINES = 500
CORE = ("cimppo_jax.divergences", "cimppo_jax.penalties", "cimppo_jax.ppo", "cimppo_jax.runs")


def _modules():
    for dirpath, _, files in os.walk(PACKAGE):
        for name in files:
            if name.endswith(".py"):
                path = os.path.join(dirpath, name)
                rel = os.path.relpath(path, ROOT)[: -len(".py")].replace(os.sep, ".")
                yield rel.removesuffix(".__init__"), path


def _imports(path, top_level_only):
    """The modules ``path`` imports (``from a import b`` counts as ``a`` and ``a.b``)."""
    with open(path) as f:
        tree = ast.parse(f.read())
    nodes = tree.body if top_level_only else list(ast.walk(tree))
    out = set()
    for node in nodes:
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names}
    return out


MODULES = dict(_modules())


def _inside(name, packages):
    return any(name == p or name.startswith(p + ".") for p in packages)


def test_divergences_import_only_jax_chex_numpy_and_the_stdlib():
    allowed = ("jax", "chex", "numpy", "math", "__future__", "cimppo_jax.divergences")
    for name, path in MODULES.items():
        if _inside(name, ("cimppo_jax.divergences",)):
            bad = {
                m
                for m in _imports(path, False)
                if not _inside(m, allowed) and m.split(".")[0] not in sys.stdlib_module_names
            }
            assert not bad, f"{name} imports {sorted(bad)}"


@pytest.mark.parametrize("backend", BACKENDS)
def test_no_backend_imports_another_and_the_core_imports_none(backend):
    for name, path in MODULES.items():
        imported = _imports(path, False)
        others = [b for b in BACKENDS if b != backend]
        if _inside(name, (backend,)):
            assert not [m for m in imported if _inside(m, others)], name
        if _inside(name, (*CORE, "cimppo_jax.analysis")):
            assert not [m for m in imported if _inside(m, (backend,))], name


def test_module_level_imports_form_no_circle():
    graph = {
        name: {m for m in _imports(path, True) if m in MODULES and m != name}
        for name, path in MODULES.items()
    }
    # A package's __init__ is imported before its submodules: an edge to it is no circle.
    state = {}

    def visit(node, trail):
        state[node] = "open"
        for nxt in graph[node]:
            if node.startswith(nxt + "."):
                continue
            if state.get(nxt) == "open":
                raise AssertionError(" -> ".join([*trail, node, nxt]))
            if nxt not in state:
                visit(nxt, [*trail, node])
        state[node] = "done"

    for node in graph:
        if node not in state:
            visit(node, [])


def test_importing_the_package_loads_nothing_heavy():
    # Every public name is loaded on first use: ``import cimppo_jax`` loads no jax.
    code = (
        "import sys, cimppo_jax; heavy = [m for m in ('jax', 'flax', 'scipy') if m in "
        "sys.modules]; print(heavy, callable(cimppo_jax.cim), callable(cimppo_jax.gae))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "[] True True"


def test_no_source_file_is_longer_than_the_limit():
    long = {}
    for top in ("cimppo_jax", "experiments", "tests"):
        for dirpath, _, files in os.walk(os.path.join(ROOT, top)):
            for name in files:
                if name.endswith(".py"):
                    path = os.path.join(dirpath, name)
                    with open(path) as f:
                        n = sum(1 for _ in f)
                    if n > MAX_LINES:
                        long[os.path.relpath(path, ROOT)] = n
    assert not long, f"over {MAX_LINES} lines: {long}"


def _trainer_dispatch(tree, names) -> list[int]:
    # Lines comparing something with a trainer's name: `kind == "brax"`, `k in ("gym", ...)`.
    lines = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Compare):
            continue
        for op, right in zip(node.ops, node.comparators, strict=True):
            sides = [node.left, right]
            if isinstance(op, (ast.In, ast.NotIn)) and isinstance(right, (ast.Tuple, ast.List)):
                sides = [node.left, *right.elts]
            if any(isinstance(x, ast.Constant) and x.value in names for x in sides):
                lines.append(node.lineno)
    return lines


def test_no_trainer_dispatch_outside_the_trainer_table():
    from cimppo_jax.trainers import TRAINERS

    found = {}
    for top in ("cimppo_jax", "experiments"):
        for dirpath, _, files in os.walk(os.path.join(ROOT, top)):
            for name in files:
                path = os.path.join(dirpath, name)
                if not name.endswith(".py") or path.endswith(
                    os.path.join("cimppo_jax", "trainers.py")
                ):
                    continue
                with open(path) as f:
                    lines = _trainer_dispatch(ast.parse(f.read()), set(TRAINERS))
                if lines:
                    found[os.path.relpath(path, ROOT)] = lines
    assert not found, f"trainer names compared outside cimppo_jax/trainers.py: {found}"
