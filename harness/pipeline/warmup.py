"""The reduced models' compiled kernels, made ready before a sweep spreads over workers."""

from __future__ import annotations

import sys
from concurrent.futures import BrokenExecutor
from dataclasses import replace

import numpy as np

from ..forms import runner
from .cases import Prepared, independent_columns
from .config import SweepConfig
from .levels import reduced_levels

__all__ = ["compile_reduced", "warm_up"]


def compile_reduced(config: SweepConfig, prepared: Prepared, name: str, progress=None,
                    attempt: int = 0) -> str:
    """One control period of reduced model `name` on one case: in the worker this runs
    on, it compiles that model's kernel (first run) or loads it from numba's cache."""
    short = replace(config, duration=config.period, sample_period=config.period)
    x = np.concatenate(config.nominal)[None, :]
    x = x[:, independent_columns(config.mechanism)]
    reduced_levels(short, name, config.params, x, config.law, levels=1)
    return name


def warm_up(executor, config: SweepConfig, prepared: Prepared, models=None) -> bool:
    """Before a sweep on a pool of workers: compile the reduced models' kernels (of
    `models`, default all of the config's) one per task, and wait. On a first run the
    workers then share the compile work (numba's on-disk cache hands each kernel to the
    others) instead of every worker compiling every kernel at once; with warm caches it
    only loads them. Says so when it compiles. Returns False when a worker died and
    broke the pool (the caller respawns it); any other failure is left to the sweep."""
    models = [m for m in (config.reduced_models if models is None else models) if m != "mujoco"]
    if executor is None or not models:
        return True
    cold = [m for m in models if not runner(config.mechanism, m, config.params).kernel_compiled()]
    if cold:
        print(f"harness: compiling the reduced models' kernels ({', '.join(cold)}; numba, "
              "once per model, cached; shared among the workers)", file=sys.stderr,
              flush=True)
    try:
        for f in [executor.submit(compile_reduced, config, prepared, m) for m in models]:
            f.result()
    except BrokenExecutor:
        return False
    except Exception:
        pass
    return True
