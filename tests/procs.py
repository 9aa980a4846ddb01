"""Process helpers of the sweep fault and soak tests."""

from __future__ import annotations

import psutil


def pool_workers(pid: int) -> list[psutil.Process]:
    """The live process-pool workers below ``pid`` (spawned children, not multiprocessing's
    resource tracker)."""
    out = []
    for child in psutil.Process(pid).children(recursive=True):
        try:
            if "spawn_main" in " ".join(child.cmdline()):
                out.append(child)
        except psutil.NoSuchProcess:
            continue
    return out
