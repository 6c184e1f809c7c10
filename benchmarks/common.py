"""Helpers the benchmark scripts share: progress lines, the machine's load,
scenarios with overrides (in the process, or as files for worker processes
and other trees), medians and timings.

The scripts run as ``python benchmarks/bench_*.py`` (this folder is then
first on ``sys.path``) and import it as ``common``. Importing it imports
no part of the package, so a script can also run another tree's code
(``PYTHONPATH=<checkout of an old commit>``, as ``bench_trials.py`` does);
:func:`run_from_this_tree` puts this checkout first instead.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import statistics
import sys
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

if TYPE_CHECKING:
    from drake_push.scenario import Scenario

#: The repository's top folder.
ROOT = Path(__file__).resolve().parents[1]

#: Overrides as dotted keys and values (``{"noise.position": 0.005}``) or
#: ``KEY=VALUE`` strings, as ``drake-push run --set`` takes them.
Overrides = Mapping[str, Any] | Iterable[str]


def run_from_this_tree() -> None:
    """Puts this checkout first on ``sys.path``: the script measures this
    tree's package, whatever is installed."""
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))


def log(message: str) -> None:
    """A progress line on stderr, stamped with the script's name and the time
    (the tables go to stdout)."""
    script = Path(sys.argv[0]).stem or "bench"
    print(f"[{script} {time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


def load() -> str:
    """The machine's load, for the progress lines and the reports (the
    timings mean little on a busy machine)."""
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f}, {five:.2f}, {fifteen:.2f} on {os.cpu_count()} cores"


def scenario_path(name: str | Path) -> Path:
    """The built-in scenario file ``name`` (a path is returned as it is)."""
    if isinstance(name, Path) or str(name).endswith((".yaml", ".yml")):
        return Path(name)
    return ROOT / "scenarios" / f"{name}.yaml"


def _pairs(overrides: Overrides) -> list[tuple[str, Any]]:
    from drake_push.scenario import parse_override

    if isinstance(overrides, Mapping):
        return list(overrides.items())
    return [parse_override(text) for text in overrides]


def load_variant(name: str | Path, overrides: Overrides = ()) -> Scenario:
    """The scenario ``name`` with ``overrides``, read by the package's loader."""
    from drake_push.scenario import load_scenario

    return load_scenario(scenario_path(name), _pairs(overrides))


def variant_file(name: str | Path, folder: Path, overrides: Overrides = ()) -> Path:
    """A copy of scenario ``name`` in ``folder`` with ``overrides`` applied, for
    jobs that take files (worker processes, another tree's code). The file is
    the original's data with only those keys changed, and is checked by the
    loader before it is written.

    Returns:
        The file; the same overrides give the same file name.
    """
    from drake_push.scenario import apply_overrides, load_scenario

    source = scenario_path(name)
    pairs = _pairs(overrides)
    load_scenario(source, pairs)  # a bad override fails here, with the loader's message
    if not pairs:
        return source
    data = apply_overrides(yaml.safe_load(source.read_text()), pairs)
    digest = hashlib.sha256(json.dumps(pairs, sort_keys=True).encode()).hexdigest()[:10]
    target = Path(folder) / f"{source.stem}_{digest}.yaml"
    target.write_text(yaml.safe_dump(data, sort_keys=False))
    return target


def median(values: Iterable[float | None], fmt: str = "{:.1f}") -> str:
    """The median of the finite values, formatted; ``-`` when there are none."""
    finite = [v for v in values if v is not None and math.isfinite(v)]
    return fmt.format(statistics.median(finite)) if finite else "-"


def timed(function: Callable[..., Any], *args: Any, **kwargs: Any) -> tuple[Any, float]:
    """``function(*args, **kwargs)`` and its wall time (s)."""
    started = time.perf_counter()
    result = function(*args, **kwargs)
    return result, time.perf_counter() - started


def best_time(function: Callable[[], Any], repeats: int = 5) -> float:
    """The least wall time (s) of ``repeats`` calls (the least disturbed),
    after one call that compiles and warms up."""
    function()
    return min(timed(function)[1] for _ in range(repeats))
