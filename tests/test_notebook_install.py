"""The notebooks' install cell, run here with ``pip`` replaced by a stub (never a network install).

Every notebook's first code cell is the same: ``REPO_URL`` (empty as committed) names the git
URL to install ``cimppo-jax`` from when it is not importable (Colab); unset, the cell says so in
one line and goes on when the package is importable (a local checkout), or stops with a one-line
error when it is not. Also checked: the "Open in Colab" badge of each notebook, and that no code
cell uses a file the installed package lacks (``experiments/`` is not installed).
"""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))
URL = "https://example.org/someone/cimppo-jax"
BADGE = (
    "[![Open In Colab](https://colab.research.google.com/assets/colab-badge.svg)]"
    "(https://colab.research.google.com/github/<OWNER>/<REPO>/blob/main/notebooks/{name})"
)


def _code(path):
    return [c.source for c in nbformat.read(path, as_version=4).cells if c.cell_type == "code"]


def _install_cell(path=None):
    return _code(path or NOTEBOOKS[0])[0]


def _run_cell(source, monkeypatch, capsys, importable=True):
    """Executes ``source`` as the kernel would; returns (pip calls, printed lines)."""
    calls = []
    monkeypatch.setattr(subprocess, "check_call", lambda cmd, **kw: calls.append(cmd))
    if not importable:
        real = importlib.util.find_spec
        monkeypatch.setattr(
            importlib.util,
            "find_spec",
            lambda name, *a: None if name == "cimppo_jax" else real(name, *a),
        )
    exec(compile(source, "<install cell>", "exec"), {"__name__": "__main__"})
    return calls, capsys.readouterr().out.splitlines()


def _with_url(source, url=URL):
    assert source.count('REPO_URL = ""\n') == 1
    return source.replace('REPO_URL = ""\n', f"REPO_URL = {url!r}\n")


def test_every_notebook_has_the_same_install_cell_with_the_url_unset():
    cells = {p.name: _install_cell(p) for p in NOTEBOOKS}
    assert len(set(cells.values())) == 1, "the install cells differ: keep them identical"
    source = next(iter(cells.values()))
    assert re.search(r'^REPO_URL = ""$', source, re.M), "commit the install cell with REPO_URL = ''"
    assert "%pip" not in source and "<org>" not in source  # plain Python, no placeholder URL


def test_unset_url_installs_nothing_and_says_so_in_one_line(monkeypatch, capsys):
    calls, lines = _run_cell(_install_cell(), monkeypatch, capsys)
    assert calls == []
    assert lines == ["REPO_URL is unset: nothing to install (cimppo_jax is importable here)"]


def test_unset_url_without_the_package_stops_with_one_line(monkeypatch, capsys):
    message = "^cimppo_jax is not installed and REPO_URL is unset"
    with pytest.raises(RuntimeError, match=message) as e:
        _run_cell(_install_cell(), monkeypatch, capsys, importable=False)
    assert "\n" not in str(e.value) and "set REPO_URL" in str(e.value)


def test_set_url_installs_from_git(monkeypatch, capsys):
    calls, lines = _run_cell(_with_url(_install_cell()), monkeypatch, capsys, importable=False)
    assert calls == [[sys.executable, "-m", "pip", "install", "-q", f"cimppo-jax @ git+{URL}"]]
    assert lines == [f"installing: -m pip install -q cimppo-jax @ git+{URL}"]


def test_set_url_with_the_package_importable_reinstalls_nothing(monkeypatch, capsys):
    calls, lines = _run_cell(_with_url(_install_cell()), monkeypatch, capsys, importable=True)
    assert calls == []
    assert len(lines) == 1 and "importable already" in lines[0]


def test_pip_command_extras_ref_and_git_prefix(monkeypatch, capsys):
    namespace = {}
    monkeypatch.setattr(subprocess, "check_call", lambda cmd, **kw: pytest.fail("pip ran"))
    exec(compile(_install_cell(), "<install cell>", "exec"), namespace)
    capsys.readouterr()
    command = namespace["pip_install_command"]
    assert command(URL)[-1] == f"cimppo-jax @ git+{URL}"
    assert command(f" git+{URL}@v0.1 ", "video,track")[-1] == (
        f"cimppo-jax[video,track] @ git+{URL}@v0.1"
    )
    assert command(URL)[:3] == [sys.executable, "-m", "pip"]  # the kernel's own interpreter


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_colab_badge(path):
    first = nbformat.read(path, as_version=4).cells[0]
    assert first.cell_type == "markdown"
    assert first.source.startswith(BADGE.format(name=path.name))
    assert "REPO_URL" in first.source  # the note says what to replace


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_code_uses_only_the_installed_package(path):
    for source in _code(path):
        assert not re.search(r"\bexperiments\b", source), (
            f"{path.name}: a code cell uses experiments/, which an install does not contain"
        )
        assert "../" not in source, f"{path.name}: a code cell reads a file of the repository"
    text = "\n".join(
        c.source for c in nbformat.read(path, as_version=4).cells if c.cell_type == "markdown"
    )
    for mention in re.finditer(r"python -m experiments", text):  # only as a from-a-clone note
        around = text[max(0, mention.start() - 300) : mention.end() + 300]
        assert "clone" in around, f"{path.name}: {text[mention.start() : mention.end() + 60]!r}"
