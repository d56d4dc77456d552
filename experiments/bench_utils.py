"""Helpers of :mod:`experiments.bench`: statistics, memory, FLOP counts, machine info, docs.

Nothing here trains anything; these are the small, separately testable pieces the
benchmark is built from.
"""

from __future__ import annotations

import datetime
import importlib.metadata
import math
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import jax
import jax.extend.core as jax_core
import jax.numpy as jnp
import numpy as np

DOC_BEGIN = "<!-- BEGIN GENERATED BENCHMARK TABLES (python -m experiments.bench) -->"
DOC_END = "<!-- END GENERATED BENCHMARK TABLES -->"

PACKAGES = ("jax", "jaxlib", "flax", "optax", "brax", "mujoco", "numpy", "gymnasium")


# ------------------------------------------------------------------------------ statistics


def median(xs: Sequence[float]) -> float:
    """The median of a non-empty sequence, as a float."""
    if not xs:
        raise ValueError("median of an empty sequence")
    return float(statistics.median(xs))


def pair_ratios(a: Sequence[float], b: Sequence[float]) -> list[float]:
    """``a[i] / b[i]`` for paired repeats (measured next to each other)."""
    if len(a) != len(b) or not a:
        raise ValueError(f"need two equal, non-empty lists of repeats, got {len(a)} and {len(b)}")
    return [float(x) / float(y) for x, y in zip(a, b, strict=True)]


def compare(
    a: Sequence[float],
    b: Sequence[float],
    *,
    b_name: str,
    ratio_key: str,
    target: float | None = None,
    target_text: str | None = None,
    cpu: tuple[Sequence[float], Sequence[float]] | None = None,
) -> dict:
    """A comparison of two paired series of steps/s.

    Holds both medians, the median of the pair-by-pair ratios ``a[i] / b[i]`` under
    ``ratio_key`` (which is not the ratio of the medians: each pair shares the machine's
    state of that moment), the pairs themselves and, with ``target``, whether the median
    ratio reaches it. ``cpu``, the two series in steps per CPU-second, adds their paired
    ratio as ``cpu_ratio``.
    """
    pairs = pair_ratios(a, b)
    out = {
        "steps_per_s": median(a),
        f"{b_name}_steps_per_s": median(b),
        ratio_key: median(pairs),
        "pair_ratios": pairs,
        "repeats": len(pairs),
    }
    if cpu is not None:
        out["cpu_ratio"] = median(pair_ratios(*cpu))
    if target is not None:
        out["target"] = target_text or f"{ratio_key} >= {target:g}"
        out["target_value"] = target
        if cpu is not None:
            out["met_cpu_time"] = bool(out["cpu_ratio"] >= target)
        out["met"] = bool(out[ratio_key] >= target)
    return out


def penalty_cost(
    penalty_sps: Sequence[float], clip_sps: Sequence[float], limit=0.10, cpu=None
) -> dict:
    """Time cost of a penalty over clip: ``median(clip_sps[i] / penalty_sps[i]) - 1``."""
    out = compare(penalty_sps, clip_sps, b_name="clip", ratio_key="ratio_vs_clip", cpu=cpu)
    cost = median([c / p for c, p in zip(clip_sps, penalty_sps, strict=True)]) - 1.0
    out["cost_over_clip"] = cost
    if cpu is not None:
        out["cpu_cost_over_clip"] = median([c / p for p, c in zip(*cpu, strict=True)]) - 1.0
    out["target"] = f"cost_over_clip <= {limit:.0%}"
    out["target_value"] = limit
    out["met"] = bool(cost <= limit)
    if cpu is not None:
        out["met_cpu_time"] = bool(out["cpu_cost_over_clip"] <= limit)
    return out


def timed(fn: Callable, *args):
    """``(result, seconds)`` of ``fn(*args)``, waiting for every output array."""
    t0 = time.perf_counter()
    out = fn(*args)
    jax.block_until_ready(out)
    return out, time.perf_counter() - t0


# ---------------------------------------------------------------------------------- memory


def memory_stats(compiled) -> dict | None:
    """XLA's buffer assignment of a compiled program, and the peak it implies.

    ``peak_bytes = argument + output - aliased (donated) + temporaries``: the device memory
    the program needs while it runs. Deterministic (no allocator noise), so it compares
    configurations exactly; it leaves out the runtime's own overhead.
    """
    try:
        ma = compiled.memory_analysis()
    except Exception:  # noqa: BLE001 - some backends do not implement it
        return None
    if ma is None:
        return None
    if isinstance(ma, (list, tuple)):
        ma = ma[0]
    arg, out = int(ma.argument_size_in_bytes), int(ma.output_size_in_bytes)
    alias, temp = int(ma.alias_size_in_bytes), int(ma.temp_size_in_bytes)
    return {
        "method": "xla_memory_analysis",
        "argument_bytes": arg,
        "output_bytes": out,
        "alias_bytes": alias,
        "temp_bytes": temp,
        "peak_bytes": arg + out - alias + temp,
    }


def max_rss_bytes() -> int:
    """This process's resident-set high-water mark (Linux reports KiB)."""
    import resource

    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return int(rss) * (1 if sys.platform == "darwin" else 1024)


# ----------------------------------------------------------------------------- FLOP counts


def _sub_jaxprs(value):
    """The jaxprs inside an equation parameter (a jaxpr, a closed jaxpr, or a tuple of them)."""
    if isinstance(value, jax_core.ClosedJaxpr):
        return [value.jaxpr]
    if isinstance(value, jax_core.Jaxpr):
        return [value]
    if isinstance(value, (tuple, list)):
        return [j for v in value for j in _sub_jaxprs(v)]
    return []


def _dot_flops(eqn) -> int:
    lhs, rhs = (v.aval.shape for v in eqn.invars[:2])
    (_, rhs_contract), (_, rhs_batch) = eqn.params["dimension_numbers"]
    rhs_free = [d for i, d in enumerate(rhs) if i not in set(rhs_contract) | set(rhs_batch)]
    # every output element is a length-K dot product: 2 K flops; prod(lhs) = batch * K * free
    return 2 * math.prod(lhs) * math.prod(rhs_free)


def jaxpr_matmul_flops(jaxpr) -> tuple[int, int]:
    """``(flops, while_loops)``: matmul FLOPs of a jaxpr, loops multiplied out.

    Counts ``dot_general`` (every dense layer, forward and backward) at ``2 x`` multiply-adds;
    a ``scan`` body counts ``length`` times, a ``cond`` its most expensive branch. A
    ``while`` loop's trip count is unknown here: its body counts once, and the number of
    such loops is returned so the caller can tell whether the count is exact.
    """
    flops, whiles = 0, 0
    for eqn in jaxpr.eqns:
        name = eqn.primitive.name
        if name == "dot_general":
            flops += _dot_flops(eqn)
            continue
        subs = [(k, j) for k, v in eqn.params.items() for j in _sub_jaxprs(v)]
        if not subs:
            continue
        counts = [(k, *jaxpr_matmul_flops(j)) for k, j in subs]
        if name == "cond":
            flops += max(f for _, f, _ in counts)
            whiles += max(w for _, _, w in counts)
        else:
            mult = int(eqn.params["length"]) if name == "scan" else 1
            flops += mult * sum(f for _, f, _ in counts)
            whiles += sum(w for _, _, w in counts) + (name == "while")
    return flops, whiles


def matmul_flops(fn: Callable, *args) -> tuple[int, int]:
    """:func:`jaxpr_matmul_flops` of ``fn(*args)`` (traced, not run)."""
    return jaxpr_matmul_flops(jax.make_jaxpr(fn)(*args).jaxpr)


def measure_matmul_peak(sizes: Sequence[int] = (1024, 2048), repeats: int = 5) -> dict:
    """This machine's float32 matmul rate: the best median over square ``jnp.dot`` sizes."""
    per_size = {}
    for n in sizes:
        key_a, key_b = jax.random.split(jax.random.PRNGKey(n))
        a = jax.random.normal(key_a, (n, n), jnp.float32)
        b = jax.random.normal(key_b, (n, n), jnp.float32)
        dot = jax.jit(jnp.dot).lower(a, b).compile()
        jax.block_until_ready(dot(a, b))
        times = [timed(dot, a, b)[1] for _ in range(repeats)]
        per_size[str(n)] = {"seconds": median(times), "flops_per_s": 2 * n**3 / median(times)}
    best = max(per_size, key=lambda n: per_size[n]["flops_per_s"])
    return {
        "method": f"median of {repeats} jitted float32 jnp.dot(n x n, n x n), best size",
        "flops_per_s": per_size[best]["flops_per_s"],
        "best_size": int(best),
        "per_size": per_size,
    }


# ---------------------------------------------------------------------------- machine info


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _mem_total() -> int | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def _git(*args) -> str | None:
    root = Path(__file__).resolve().parents[1]
    try:
        out = subprocess.run(
            ["git", *args], cwd=root, capture_output=True, text=True, timeout=10, check=True
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


def machine_info(argv: Sequence[str]) -> dict:
    """The machine, the versions and the command of a benchmark run."""
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = None
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:
        cores = os.cpu_count()
    dirty = _git("status", "--porcelain")
    return {
        "command": " ".join(["python", "-m", "experiments.bench", *argv]),
        "started_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "cpu": _cpu_model(),
        "cpu_cores_usable": cores,
        "memory_total_bytes": _mem_total(),
        "jax_backend": jax.default_backend(),
        "jax_devices": [str(d) for d in jax.devices()],
        "device_kind": jax.devices()[0].device_kind,
        "xla_flags": os.environ.get("XLA_FLAGS"),
        "versions": versions,
        "git_commit": _git("rev-parse", "HEAD"),
        "git_dirty": None if dirty is None else bool(dirty),
    }


# ---------------------------------------------------------------------------------- numbers


def finite_positive(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x > 0


def fmt_rate(x: float | None) -> str:
    """``123k`` / ``1.23M`` style for steps/s."""
    if x is None:
        return "-"
    if x >= 1e6:
        return f"{x / 1e6:.2f}M"
    if x >= 1e4:
        return f"{x / 1e3:.0f}k"
    if x >= 1e3:
        return f"{x / 1e3:.1f}k"
    return f"{x:.0f}"


def fmt_bytes(x: int | None) -> str:
    if x is None:
        return "-"
    for unit, size in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if x >= size:
            return f"{x / size:.1f} {unit}"
    return f"{x} B"


def fmt_flops(x: float | None) -> str:
    if x is None:
        return "-"
    for unit, size in (("TFLOP/s", 1e12), ("GFLOP/s", 1e9), ("MFLOP/s", 1e6)):
        if x >= size:
            return f"{x / size:.2f} {unit}"
    return f"{x:.0f} FLOP/s"


def to_jsonable(obj):
    """Replaces NumPy scalars and arrays (and non-finite floats, as ``None``) for JSON."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, (np.generic, jax.Array)):
        obj = np.asarray(obj).tolist()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


# ------------------------------------------------------------------------------------- docs


def write_generated_section(path: Path, body: str, title: str = "# Benchmarks") -> None:
    """Puts ``body`` between the generated-section markers of ``path``.

    Text outside the markers (hand-written analysis) is kept. A file without markers gets
    the section appended; a missing file is created with ``title``.
    """
    path = Path(path)
    block = f"{DOC_BEGIN}\n{body.rstrip()}\n{DOC_END}\n"
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(f"{title}\n\n{block}")
        return
    text = path.read_text()
    start, end = text.find(DOC_BEGIN), text.find(DOC_END)
    if start < 0 or end < start:
        path.write_text(text.rstrip() + "\n\n" + block)
        return
    rest = text[end + len(DOC_END) :].lstrip("\n")
    path.write_text(text[:start] + block + ("\n" + rest if rest else ""))
