"""CI: print the installed versions of what the project depends on; with --check FILE,
fail unless every ``name==version`` pin of that constraints file is what is installed."""

from __future__ import annotations

import argparse
import importlib.metadata
import re
import sys

from cimppo_jax import compat


def pins(path: str) -> dict[str, str]:
    out = {}
    for line in open(path, encoding="utf-8"):
        line = line.split("#", 1)[0].strip()
        m = re.fullmatch(r"([A-Za-z0-9_.\-]+)==([^;\s]+)", line)
        if m:
            out[re.sub(r"[-_.]+", "-", m.group(1)).lower()] = m.group(2)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(allow_abbrev=False)
    p.add_argument("--check", metavar="CONSTRAINTS", default=None)
    p.add_argument("--label", default="versions")
    args = p.parse_args(argv)
    print(f"{args.label}: " + ", ".join(f"{k} {v}" for k, v in compat.versions().items()))
    if args.check is None:
        return 0
    wrong = []
    for name, want in pins(args.check).items():
        try:
            have = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            have = None
        if have != want:
            wrong.append(f"{name} {have} (pinned {want})")
    if wrong:
        print(f"{args.check}: {len(wrong)} installed versions differ: " + "; ".join(wrong))
        return 1
    print(f"{args.check}: all {len(pins(args.check))} pins installed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
