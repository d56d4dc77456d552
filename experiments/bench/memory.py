"""Memory figures: XLA's buffer assignment of a compiled program, the process's peak RSS."""

from __future__ import annotations

import sys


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
