"""Batched numeric code from sympy expressions, generated once and cached on disk.

`generate` turns a list of expressions into the source of one NumPy function:
common subexpressions are shared (``sympy.cse``), every argument group is an
array whose last axis lists its symbols (``batch x len(group)``), parameters
are a flat vector, and the result is one ``batch x *shape`` array. Constants
broadcast, so a zero entry of a matrix costs nothing.

The source text is cached under ``$XDG_CACHE_HOME/reduced_model`` (default
``~/.cache``) keyed by the caller's fingerprint, so a later process skips the
symbolic derivation altogether.
"""

from __future__ import annotations

import hashlib
import os
import sys
import tempfile
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import sympy as sp
from sympy.printing.numpy import NumPyPrinter

from .selections import SelectionPrinter, numpy_functions

__all__ = ["generate", "compile_source", "cache_dir", "store_atomically", "CODEGEN_VERSION",
           "Printer"]

#: Bump when the generated code's layout changes, to invalidate old caches.
CODEGEN_VERSION = "5"


def cache_dir() -> Path:
    root = os.environ.get("REDUCED_MODEL_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "reduced_model")
    return Path(root)


class Printer(SelectionPrinter, NumPyPrinter):
    def __init__(self):
        super().__init__({"fully_qualified_modules": False, "inline": True,
                          "allow_unknown_functions": False})


def generate(name: str, arg_groups: Sequence[tuple[str, Sequence[sp.Symbol]]],
             parameters: Sequence[sp.Symbol], exprs: Sequence[sp.Expr],
             shape: tuple[int, ...]) -> str:
    """Source of ``def name(*groups, p)`` returning ``batch x *shape`` values of `exprs`.

    `exprs` is the flattened (row-major) list for `shape`.
    """
    if int(np.prod(shape)) != len(exprs):
        raise ValueError(f"shape {shape} does not hold {len(exprs)} expressions")
    printer = Printer()
    replacements, reduced = sp.cse(list(exprs), symbols=sp.numbered_symbols("_x"),
                                   optimizations="basic")
    lines = [f"def {name}({', '.join(g for g, _ in arg_groups)}, p):"]
    lines.append(f"    _batch = {arg_groups[0][0]}.shape[0]")
    for group, syms in arg_groups:
        for k, s in enumerate(syms):
            lines.append(f"    {printer.doprint(s)} = {group}[:, {k}]")
    for k, s in enumerate(parameters):
        lines.append(f"    {printer.doprint(s)} = p[{k}]")
    for sym, expr in replacements:
        lines.append(f"    {printer.doprint(sym)} = {printer.doprint(expr)}")
    # The arguments' dtype: float64, or complex128 for a complex-step derivative
    # (reduced_model.sensitivity), which needs every operation to carry it.
    dtypes = ", ".join(g for g, _ in arg_groups)
    lines.append(f"    _out = np.empty((_batch, {len(exprs)}), dtype=np.result_type({dtypes}, p))")
    for k, expr in enumerate(reduced):
        lines.append(f"    _out[:, {k}] = {printer.doprint(expr)}")
    lines.append(f"    return _out.reshape((_batch,) + {tuple(shape)!r})")
    return "\n".join(lines) + "\n"


_NAMESPACE = {"np": np, "numpy": np, **numpy_functions()}


def compile_source(source: str, name: str) -> Callable[..., np.ndarray]:
    namespace = dict(_NAMESPACE)
    # NumPyPrinter emits bare names of numpy functions (sin, cos, sqrt, ...).
    namespace.update({k: getattr(np, k) for k in dir(np) if not k.startswith("_")})
    exec(compile(source, f"<reduced_model:{name}>", "exec"), namespace)
    return namespace[name]


_announced: list = []


def cache_digest(key: str) -> str:
    """The file stem of the source cached under `key` (and of numba's cache of it)."""
    return hashlib.sha256((CODEGEN_VERSION + key).encode()).hexdigest()[:24]


def cached_module(key: str, build: Callable[[], str]) -> str:
    """The source text cached under `key`, built (and stored atomically) on a miss."""
    path = cache_dir() / f"{cache_digest(key)}.py"
    try:
        return path.read_text()
    except OSError:
        pass
    if not _announced:
        # A model not cached yet (the first run on a machine, a new file or parameter
        # set) derives its equations symbolically: say so, or a minute of silence looks
        # like a hang.
        print("reduced_model: deriving and generating the code of a model not cached yet "
              f"(once per model; cached in {cache_dir()})", file=sys.stderr, flush=True)
        _announced.append(True)
    source = build()
    store_atomically(path, lambda fh: fh.write(source))
    return source


def store_atomically(path: Path, write: Callable, *, binary: bool = False) -> None:
    """Put a file into the cache whole or not at all: `write(fh)` fills a temporary file
    beside `path`, which then replaces it. A read-only cache only costs time."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile("wb" if binary else "w", dir=path.parent,
                                         delete=False, suffix=".tmp") as fh:
            write(fh)
        os.replace(fh.name, path)
    except OSError:
        pass
