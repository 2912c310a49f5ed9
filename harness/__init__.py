"""A MuJoCo validation harness for closed-chain mechanisms (README.md).

``import harness`` loads nothing heavy: the Python API (:mod:`harness.api`: ``validate``,
``simulate``, ``power``, ``roa``, ``fit``, ``tune``, ``compare``, ``params``, ``design``,
``sensors``, the result types) is loaded on first use of one of its names (PEP 562), and
MuJoCo, numba and sympy only when a function runs. ``harness.testing`` holds the pytest
helpers (``assert_consistent``, ``assert_no_regression``, ``assert_meets``)."""

_API = ("validate", "simulate", "params", "power", "roa", "sensors", "design", "fit",
        "tune", "compare", "read_run", "Run", "PowerResult", "RoaResult", "FitResult",
        "TuneResult",
        "CompareResult", "DesignResult", "SensorsResult", "ParamsResult",
        "HarnessArgumentError")

__all__ = list(_API) + ["api", "testing"]


def __getattr__(name):
    # By importlib rather than an import statement: this package imports nothing itself
    # (tests/test_layout.py), and importing it builds and compiles nothing.
    import importlib
    if name in _API:
        return getattr(importlib.import_module("harness.api"), name)
    if name in ("api", "testing"):
        return importlib.import_module(f"harness.{name}")
    raise AttributeError(f"module 'harness' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
