"""The command line: which sections run, in which order, and where their results go."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
import warnings
from collections.abc import Sequence
from pathlib import Path

import jax

from experiments.bench import (
    backends,
    cliff,
    devices,
    fused,
    host,
    limits,
    report,
    scaling,
    update,
)
from experiments.bench.machine import machine_info, to_jsonable
from experiments.bench.memory import max_rss_bytes
from experiments.bench.section import Context, Section
from experiments.bench.settings import Sizes, full_sizes, playground_sizes, quick_sizes
from experiments.bench.timing import log

# In run order; a section with ``part_of`` runs when that one is selected.
REGISTRY: tuple[Section, ...] = (
    cliff.SECTION,
    limits.PEAK,
    fused.SECTION,
    limits.SECTION,
    scaling.SECTION,
    host.SECTION,
    backends.SECTION,
    devices.SECTION,
    update.SECTION,
)
SECTIONS = tuple(s.name for s in REGISTRY if s.part_of is None)
#: The sections ``--playground`` sizes (the others keep their Brax and Box2D settings).
PLAYGROUND_SECTIONS = ("cliff", "fused", "limits")
DEFAULT_DOC = Path(__file__).resolve().parents[2] / "docs" / "BENCHMARKS.md"
DESCRIPTION = (
    "Throughput benchmark: Brax's batch-size cliff, the fused trainer against Brax's PPO, "
    "its limits, its scaling, "
    "the host adapter, Brax's physics backends, forced host devices, the update alone."
)


def targets(results: dict) -> list[dict]:
    """Every target of the sections in ``results``, with its value and whether it is met."""
    return report.targets(results, REGISTRY)


def render_markdown(results: dict) -> str:
    """The generated tables of docs/BENCHMARKS.md."""
    return report.render_markdown(results, REGISTRY)


def parse_args(argv):
    p = argparse.ArgumentParser(
        prog="python -m experiments.bench", description=DESCRIPTION, allow_abbrev=False
    )
    size = p.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_true", help="sizes for a 2-core CPU (< 10 min)")
    size.add_argument("--full", action="store_true", help="published sizes, for a GPU")
    size.add_argument(
        "--playground",
        action="store_true",
        help="the cliff, fused and limits sections on MuJoCo Playground's CartpoleSwingup "
        "and CheetahRun (needs the playground extra; --sections cliff,fused,limits)",
    )
    p.add_argument("--out", type=Path, default=Path("runs/bench"), help="folder for bench.json")
    p.add_argument(
        "--sections",
        default=",".join(SECTIONS),
        help=f"comma-separated subset of {','.join(SECTIONS)}",
    )
    p.add_argument("--repeats", type=int, default=None, help="timed repeats per figure")
    p.add_argument("--doc", type=Path, default=DEFAULT_DOC, help="Markdown file to update")
    p.add_argument("--no-doc", action="store_true", help="do not touch the Markdown file")
    p.add_argument(
        "--from-json",
        type=Path,
        default=None,
        metavar="BENCH_JSON",
        help="measure nothing: rewrite the Markdown tables from an earlier bench.json",
    )
    args = p.parse_args(argv)
    sections = [x.strip() for x in args.sections.split(",") if x.strip()]
    bad = sorted(set(sections) - set(SECTIONS))
    if bad or not sections:
        p.error(f"invalid sections {bad or sections}; valid choices are {list(SECTIONS)}")
    args.sections = sections
    if args.playground and not set(sections) <= set(PLAYGROUND_SECTIONS):
        p.error(
            f"--playground sizes the sections {list(PLAYGROUND_SECTIONS)} only; got "
            f"--sections {','.join(sections)}"
        )
    if args.playground:
        from cimppo_jax.brax import playground

        try:
            playground.require()
        except ValueError as e:
            p.error(str(e))
    if args.repeats is not None and args.repeats < 1:
        p.error(f"--repeats must be >= 1, got {args.repeats}")
    return args


def run(
    sizes: Sizes,
    sections: Sequence[str],
    out_dir: Path,
    argv: Sequence[str],
    doc: Path | None = None,
) -> dict:
    """Runs ``sections`` at ``sizes``; writes ``out_dir/bench.json`` (and ``doc``).

    ``bench.json`` is rewritten after every section, so a partial run keeps what it measured.
    """
    t0 = time.perf_counter()
    out_dir.mkdir(parents=True, exist_ok=True)
    results = {
        "machine": machine_info(argv),
        "sizes": sizes.name,
        "repeats": sizes.repeats,
        "sections": list(sections),
    }

    def save():
        results["wall_s"] = time.perf_counter() - t0
        results["max_rss_bytes"] = max_rss_bytes()
        (out_dir / "bench.json").write_text(json.dumps(to_jsonable(results), indent=2))

    ctx = Context(results=results)
    times = results["section_times"] = {}
    cores = results["machine"]["cpu_cores_usable"] or 1
    for sec in REGISTRY:
        if (sec.part_of or sec.name) not in sections:
            continue
        if not sec.shares_programs:
            ctx.cache.clear()  # no later section reuses a compiled program: free them
        load0, c0, w0 = os.getloadavg()[0], time.process_time(), time.perf_counter()
        results[sec.name] = sec.measure(sizes, ctx)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        times[sec.name] = {
            "wall_s": wall,
            "cpu_s": cpu,
            "cpu_share": cpu / (wall * cores),
            "loadavg_start": load0,
            "loadavg_end": os.getloadavg()[0],
        }
        save()
    ctx.cache.clear()
    results["targets"] = targets(results)
    save()
    if doc is not None:
        report.write_generated_section(doc, render_markdown(results))
    log(f"done in {results['wall_s']:.0f} s: {out_dir / 'bench.json'}")
    return results


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parse_args(argv)
    if args.from_json is not None:
        results = json.loads(args.from_json.read_text())
        report.write_generated_section(args.doc, render_markdown(results))
        log(f"tables of {args.from_json} written to {args.doc}")
        return
    full = args.full or (not args.quick and jax.default_backend() != "cpu")
    if args.playground:
        sizes = playground_sizes()
    else:
        sizes = full_sizes() if full else quick_sizes()
    if args.repeats is not None:
        sizes = dataclasses.replace(sizes, repeats=args.repeats)
    log(f"{sizes.name} sizes on {jax.default_backend()}; sections {','.join(args.sections)}")
    warnings.filterwarnings("ignore", message=".*Brax System.*")
    run(sizes, args.sections, args.out, argv, None if args.no_doc else args.doc)
