"""Runs every notebook in ``notebooks/`` top to bottom, and checks the committed files.

Each notebook is executed in a fresh Jupyter kernel of this interpreter (nbclient) with
``CIMPPO_NOTEBOOK_SIZE=ci``, the size switch that makes a notebook run in a minute or two on a
CPU; any cell error fails its test. Its first code cell, the install cell, finds the package
importable here and installs nothing (tests/test_notebook_install.py tests that cell).
``MPLBACKEND`` is not passed on, so the kernel draws with matplotlib's inline backend, as in
Jupyter, and every notebook must show at least one figure.
The committed notebooks must hold no outputs and no execution counts, so that running them
locally and committing does not bloat git: ``python tests/test_notebooks.py --strip`` strips
them (outputs, execution counts and timings, widget state, the kernel's version).
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import pytest

# End to end (subprocesses, whole runs): CI runs them with `pytest -m slow`.
pytestmark = pytest.mark.slow

try:
    import resource  # Unix: CPU time of the kernel process
except ImportError:  # pragma: no cover - Windows
    resource = None

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK_DIR = ROOT / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))
EXPECTED = (
    "01_quickstart.ipynb",
    "02_kl_asymmetry_and_cim.ipynb",
    "03_paper_reproduction.ipynb",
    "04_losses_in_your_own_code.ipynb",
)
CELL_TIMEOUT_S = 600
KERNEL_NAME = "cimppo-notebook-test"
STRIP_HINT = "strip it: python tests/test_notebooks.py --strip"


def _code_cells(nb):
    return [c for c in nb.cells if c.cell_type == "code"]


def test_the_notebooks_exist():
    assert {p.name for p in NOTEBOOKS} >= set(EXPECTED)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_committed_notebook_is_stripped(path):
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    for i, cell in enumerate(_code_cells(nb)):
        assert cell.outputs == [], f"{path.name}: code cell {i} has outputs; {STRIP_HINT}"
        assert cell.execution_count is None, (
            f"{path.name}: code cell {i} has an execution count; {STRIP_HINT}"
        )
    assert "widgets" not in nb.metadata, f"{path.name} holds widget state; {STRIP_HINT}"
    assert nb.metadata.get("kernelspec", {}).get("name") == "python3"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_installs_first_and_has_a_size_switch(path):
    cells = _code_cells(nbformat.read(path, as_version=4))
    # The install cell (REPO_URL; tests/test_notebook_install.py runs it with a stub pip).
    assert "def ensure_cimppo_jax(" in cells[0].source
    assert any("CIMPPO_NOTEBOOK_SIZE" in c.source for c in cells[:4])


@pytest.fixture
def kernel_name(tmp_path_factory, monkeypatch):
    """A kernelspec that starts ipykernel with this interpreter (whatever is on PATH)."""
    root = tmp_path_factory.getbasetemp() / "jupyter"
    spec_dir = root / "kernels" / KERNEL_NAME
    spec_dir.mkdir(parents=True, exist_ok=True)
    spec = {
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "cimppo-jax notebook test",
        "language": "python",
    }
    (spec_dir / "kernel.json").write_text(json.dumps(spec))
    monkeypatch.setenv("JUPYTER_PATH", str(root))  # where jupyter_client looks for kernelspecs
    return KERNEL_NAME


def _children_cpu_s():
    if resource is None:
        return float("nan")
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _image_outputs(nb):
    return [
        mime
        for cell in _code_cells(nb)
        for out in cell.outputs
        for mime in out.get("data", {})
        if mime.startswith("image/")
    ]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs_top_to_bottom(path, kernel_name, tmp_path):
    nb = nbformat.read(path, as_version=4)
    env = dict(os.environ, CIMPPO_NOTEBOOK_SIZE="ci")
    env.pop("MPLBACKEND", None)  # the kernel's inline backend, as in Jupyter
    env.pop("CIMPPO_RESULTS_DIR", None)  # notebook 3 runs its own small sweep
    client = nbclient.NotebookClient(
        nb,
        kernel_name=kernel_name,
        timeout=CELL_TIMEOUT_S,
        resources={"metadata": {"path": str(NOTEBOOK_DIR)}},  # the kernel's working directory
    )
    start, cpu_start = time.perf_counter(), _children_cpu_s()
    try:
        client.execute(env=env)  # raises CellExecutionError on the first failing cell
    finally:
        # The executed notebook, to look at after a failure (pytest keeps recent tmp dirs).
        nbformat.write(nb, tmp_path / path.name)
    # The kernel is a child process, reaped at shutdown: its CPU time is that of the children.
    print(
        f"{path.name}: {time.perf_counter() - start:.0f} s wall, "
        f"{_children_cpu_s() - cpu_start:.0f} s CPU at CIMPPO_NOTEBOOK_SIZE=ci"
    )
    assert _image_outputs(nb), f"{path.name} drew no figure"


def strip(path) -> bool:
    """Removes outputs, execution counts and timings, widget state and the kernel's version.

    Returns True if the file changed.
    """
    nb = nbformat.read(path, as_version=4)
    before = nbformat.writes(nb)
    nb.metadata.pop("widgets", None)
    if "language_info" in nb.metadata:  # the kernel fills in its Python version, lexer...
        nb.metadata["language_info"] = {"name": nb.metadata["language_info"].get("name", "python")}
    for cell in nb.cells:
        cell.metadata.pop("execution", None)
        if cell.cell_type == "code":
            cell.outputs = []
            cell.execution_count = None
    after = nbformat.writes(nb)
    if after != before:
        nbformat.write(nb, path)
    return after != before


if __name__ == "__main__":
    if sys.argv[1:] != ["--strip"]:
        sys.exit("usage: python tests/test_notebooks.py --strip")
    for path in NOTEBOOKS:
        print(f"{path.relative_to(ROOT)}: {'stripped' if strip(path) else 'clean'}")
