"""Experiment sweeps: many closed-loop runs over a grid of configurations and seeds, summarised
with confidence intervals (``bvm sweep SWEEP.toml --out DIR``).

- :mod:`bvm.sweep.keys`: configuration keys by dotted path (``filter.eps``, ``audition.n_bands``).
- :mod:`bvm.sweep.spec`: sweep files (TOML), expanded to validated runs.
- :mod:`bvm.sweep.task`: one run in a worker (threads pinned, atomic folder, failures recorded).
- :mod:`bvm.sweep.executors`: serial or Ray execution.
- :mod:`bvm.sweep.runner`: the sweep folder, resuming, interruption, progress.
- :mod:`bvm.sweep.stats` and :mod:`bvm.sweep.aggregate`: mean, sd, bootstrap intervals, paired
  differences, Fig. 12 with bands.
"""

from bvm.sweep.executors import EXECUTORS, LocalExecutor, RayExecutor, make_executor
from bvm.sweep.keys import SweepError, apply_overrides
from bvm.sweep.runner import SweepReport, run_sweep
from bvm.sweep.spec import SweepOptions, SweepRun, SweepSpec, load_sweep, parse_sweep
from bvm.sweep.stats import Summary, paired_difference, summarise

__all__ = ["EXECUTORS", "LocalExecutor", "RayExecutor", "make_executor", "SweepError", "apply_overrides",
           "SweepReport", "run_sweep", "SweepOptions", "SweepRun", "SweepSpec", "load_sweep", "parse_sweep",
           "Summary", "paired_difference", "summarise"]
