"""CI: pyproject.toml's dependencies (and the dev extra) with every upper bound removed,
one requirement a line, for the install that tries the newest versions."""

from __future__ import annotations

import sys

import tomllib
from packaging.requirements import Requirement

CAPS = ("<", "<=", "~=", "==", "===")


def uncap(text: str) -> str:
    req = Requirement(text)
    extras = f"[{','.join(sorted(req.extras))}]" if req.extras else ""
    kept = ",".join(str(s) for s in req.specifier if s.operator not in CAPS)
    return f"{req.name}{extras}{kept}"


def main() -> int:
    path = sys.argv[1] if len(sys.argv) > 1 else "pyproject.toml"
    with open(path, "rb") as f:
        project = tomllib.load(f)["project"]
    reqs = project["dependencies"] + project["optional-dependencies"]["dev"]
    print("\n".join(uncap(r) for r in reqs))
    return 0


if __name__ == "__main__":
    sys.exit(main())
