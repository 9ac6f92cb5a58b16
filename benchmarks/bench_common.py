"""What the benchmark scripts share: the CPU's name, child-process CPU time, the Monte-Carlo spread, a timed child.

The scripts are run as ``python benchmarks/NAME.py``, so this module is importable beside them.
"""

from __future__ import annotations

import json
import os
import platform
import resource
import subprocess
import sys
from pathlib import Path

#: The initial-state spread of the benchmarked 1000-run Monte-Carlo (thesis/3.7.3, ``[monte_carlo]``).
MONTE_CARLO = {
    "initial_eta": {"distribution": "normal", "std": [1.0, 1.0, 0.1]},
    "initial_nu": {"distribution": "uniform", "low": -0.05, "high": 0.05},
}


def cpu_model() -> str:
    """The CPU model name (/proc/cpuinfo, as lscpu's "Model name"), or the platform's processor string."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def children_cpu() -> float:
    """User + system CPU seconds of the finished child processes."""
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def child_result(src: str, code: str, env_extra: dict[str, str] | None = None) -> dict[str, float]:
    """Run ``python -c code`` with ``src`` first on ``PYTHONPATH``; the JSON object it prints after ``RESULT``.

    The A/B scripts time each source tree in a fresh process this way; a child that fails (no
    ``RESULT`` line) stops the benchmark with the end of its error output.
    """
    env = {**os.environ, "PYTHONPATH": str(Path(src).resolve()), **(env_extra or {})}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT")]
    if not lines:
        raise SystemExit(proc.stderr[-2000:])
    result: dict[str, float] = json.loads(lines[0][len("RESULT") :])
    return result
