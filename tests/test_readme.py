"""The README stays a two-minute read: the install and three commands on its first screen,
short sections, and links into docs/ that lead somewhere (issue 29)."""

import os
import re

ROOT = os.path.join(os.path.dirname(__file__), "..")

#: The main job's picture, committed with the main job's own work (issue 29, point 2).
PICTURE = "docs/img/main-job.png"


def _read(path):
    with open(os.path.join(ROOT, path)) as f:
        return f.read()


def _slug(heading):
    # GitHub's anchor of a heading: lower case, punctuation dropped, spaces to dashes.
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def test_first_screen_has_the_install_the_three_commands_and_the_picture():
    first = "\n".join(_read("README.md").splitlines()[:30])
    for command in (
        'pip install -e ".[dev,envpool]" -c constraints.txt',
        "python -m experiments.sweep ",
        "python -m experiments.sweep --penalty cim --kernel biweight",
        "python -m pytest -q",
    ):
        assert command in first, command
    assert f"]({PICTURE})" in first


def test_the_readme_is_short_and_its_paragraphs_too():
    text = _read("README.md")
    assert len(text.splitlines()) <= 150
    prose = [
        block
        for block in re.sub(r"```.*?```", "", text, flags=re.S).split("\n\n")
        if block.strip() and not block.lstrip().startswith(("#", "-"))
    ]
    assert max(len(b.strip().splitlines()) for b in prose) <= 12


def test_links_lead_to_files_and_headings():
    for doc in ("README.md", "docs/USAGE.md"):
        base = os.path.dirname(doc)
        for target in re.findall(r"\]\(([^)\s]+)\)", _read(doc)):
            if "://" in target:
                continue
            path, _, anchor = target.partition("#")
            rel = os.path.normpath(os.path.join(base, path))
            if rel == os.path.normpath(PICTURE):
                continue  # may not be committed yet
            assert os.path.exists(os.path.join(ROOT, rel)), f"{doc}: {target}"
            if anchor:
                headings = re.findall(r"^#+ (.+)$", _read(rel), flags=re.M)
                assert anchor in {_slug(h) for h in headings}, f"{doc}: {target}"
