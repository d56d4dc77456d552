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
    want = pins(args.check)
    installed = {
        re.sub(r"[-_.]+", "-", d.metadata["Name"]).lower(): d.version
        for d in importlib.metadata.distributions()
    }
    # Every installed distribution that is pinned must be at its pin, and the packages a
    # run records must all be pinned; pins of packages nothing here needs are only counted.
    wrong = [
        f"{n} {v} (pinned {want[n]})"
        for n, v in sorted(installed.items())
        if n in want and v != want[n]
    ]
    unpinned = [n for n in compat.PACKAGES if n != "cimppo-jax" and n not in want]
    if wrong or unpinned:
        print(
            f"{args.check}: installed versions differ: {'; '.join(wrong) or 'none'}; "
            f"not pinned: {', '.join(unpinned) or 'none'}"
        )
        return 1
    absent = sorted(set(want) - set(installed))
    print(
        f"{args.check}: {len(want) - len(absent)} pins installed as pinned"
        + (
            f" ({len(absent)} pinned packages not needed here: {', '.join(absent)})"
            if absent
            else ""
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
