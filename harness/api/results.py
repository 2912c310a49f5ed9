"""The typed results of the Python API (:mod:`harness`): a validate :class:`Run`, and one
record per study holding its ``--json`` content. Plain data: nothing here imports MuJoCo,
numba or sympy; pandas only inside :meth:`Run.cases_frame`."""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["Run", "PowerResult", "RoaResult", "FitResult", "CompareResult", "DesignResult",
           "SensorsResult", "ParamsResult", "read_cases", "read_run", "severity",
           "worst_variable"]


def _value(text):
    """A cases.csv cell as Python: a number as float, True/False as bool, '' as None,
    anything else (a verdict, an outcome, a pair) as its text."""
    if text is None or text == "":
        return None
    if text in ("True", "False"):
        return text == "True"
    try:
        return float(text)
    except ValueError:
        return text


def _start_columns(run_dir) -> list[str]:
    """The initial-state columns of a cases.csv, in the file's order (as the store reads
    them: before ``verdict`` in the per-pair layout, the unprefixed ones in the per-case
    one)."""
    with open(Path(run_dir) / "cases.csv", newline="") as fh:
        keys = next(csv.reader(fh), [])
    if "pair" in keys and "verdict" in keys:
        return keys[2:keys.index("verdict")]
    return [k for k in keys if ":" not in k and k not in ("case", "observed_order")]


def read_cases(run_dir) -> list[dict]:
    """One dict per case and pair of a run's ``cases.csv``, whichever of its two layouts
    the run has: ``case`` (int), ``pair`` (``"mujoco~redundant"``), ``start`` (the case's
    initial state, {column: value} in the state's units, named as cases.csv names them:
    ``theta0``, ``crank_dot0``, the region's deviations ``d_crank``), those columns again
    at the top level, ``verdict``, ``passes`` (bool), and the numbers as floats
    (``max_<var>`` the largest discrepancy of variable <var> in its unit,
    ``allowance_<var>``, ``t_max_<var>`` in s, ...); an empty cell is None."""
    from ..pipeline.store import read_cases as rows_of
    names = _start_columns(run_dir)
    out = []
    for row in rows_of(Path(run_dir)):
        start = {k: float(v) for k, v in zip(names, row["start"])}
        item = {k: _value(v) for k, v in row.items()
                if k not in ("case", "pair", "start") and k not in start}
        out.append({"case": int(row["case"]), "pair": row["pair"], "start": start,
                    **start, **item})
    return out


def severity(row: dict, variable: str) -> float | None:
    """How far a row's `variable` is from passing, the one ranking of the API and of
    :mod:`harness.testing`: its largest discrepancy over its allowance; with no allowance
    (missing or zero) the raw discrepancy; None when no discrepancy is recorded."""
    d = row.get(f"max_{variable}")
    if d is None:
        return None
    a = row.get(f"allowance_{variable}")
    return d / a if a else d


def worst_variable(row: dict, variables) -> str | None:
    """The row's variable of the largest :func:`severity` (None if none is recorded)."""
    ranked = [(severity(row, v), v) for v in variables]
    ranked = [(s, v) for s, v in ranked if s is not None]
    return max(ranked, key=lambda sv: sv[0])[1] if ranked else None


def _variables(rows) -> list[str]:
    return [k[4:] for k in (rows[0] if rows else {}) if k.startswith("max_")
            and not k.startswith("max_residual")]


@dataclass(frozen=True, repr=False)
class Run:
    """A validate run.

    ``summary``: summary.json as a dict (its ``pairs``, ``outcomes``, ``tolerance``,
    ``gate``, ``configuration``, ``timing``, ...; docs/verdict.md says what each holds).
    ``cases``: one dict per case and pair (see :func:`read_cases`), numbers as floats.
    ``exit_code``: what ``harness validate`` would exit with (0 every gated case passes,
    1 some case of a gated pair fails, 130 interrupted). ``run_dir``: the run directory,
    or None when the run kept no files (``no_logs=True`` without ``out``)."""

    summary: dict
    cases: list
    exit_code: int
    run_dir: Path | None = None

    @property
    def consistent(self) -> bool:
        """True when every case of every gated pair passes (the exit code 0)."""
        return self.exit_code == 0

    @property
    def mechanism(self) -> str:
        return self.summary.get("mechanism", "")

    @property
    def pairs(self) -> list[str]:
        """The pair keys (``model_a~model_b``) of the run, as cases.csv names them."""
        return list(dict.fromkeys(r["pair"] for r in self.cases))

    @property
    def variables(self) -> list[str]:
        """The compared variables (the ``max_<var>`` columns)."""
        return _variables(self.cases)

    @property
    def gated(self) -> list[str]:
        """The pairs the exit code counts."""
        return list((self.summary.get("gate") or {}).get("pairs", ()))

    def failing(self) -> list[dict]:
        """The rows of the gated pairs that fail (``passes`` False)."""
        return [r for r in self.cases if r["pair"] in self.gated and r.get("passes") is False]

    def worst(self, n: int = 5, *, variable: str | None = None, pair: str | None = None) -> list:
        """The `n` rows with the largest ``max_<variable>`` (default: ranked by
        :func:`severity`, the largest discrepancy relative to its allowance, a missing or
        zero allowance by the raw discrepancy), of `pair` (default: every pair), largest
        first."""
        rows = [r for r in self.cases if pair is None or r["pair"] == pair]
        if variable is None:
            def key(r):
                v = worst_variable(r, self.variables)
                return severity(r, v) if v is not None else float("-inf")
        else:
            if variable not in self.variables:
                raise ValueError(f"variable {variable!r}: not compared in this run "
                                 f"({', '.join(self.variables)})")

            def key(r):
                return r.get(f"max_{variable}") or 0.0
        return sorted(rows, key=key, reverse=True)[:n]

    def cases_frame(self):
        """``cases`` as a pandas DataFrame (pandas is not a dependency of the harness:
        ImportError naming it when it is not installed)."""
        try:
            import pandas
        except ImportError as exc:
            raise ImportError("Run.cases_frame() needs pandas (pip install pandas); "
                              "Run.cases holds the same rows as dicts") from exc
        return pandas.DataFrame(self.cases)

    def _counts(self) -> dict:
        out = {}
        for r in self.cases:
            out.setdefault(r["pair"], {}).setdefault(r.get("verdict"), 0)
            out[r["pair"]][r.get("verdict")] += 1
        return out

    def __repr__(self) -> str:
        n = len({r["case"] for r in self.cases})
        pairs = "; ".join(f"{p}: " + ", ".join(f"{c} {v}" for v, c in counts.items())
                          for p, counts in self._counts().items())
        return (f"<Run {self.mechanism}: {n} cases, {'consistent' if self.consistent else 'not consistent'}"
                f" (exit {self.exit_code}); {pairs}; run_dir={str(self.run_dir) if self.run_dir else None}>")

    def _repr_html_(self) -> str:
        import html
        rows = []
        for p, counts in self._counts().items():
            worst = self.worst(1, pair=p)
            figure = ""
            if worst and self.variables:
                r = worst[0]
                v = worst_variable(r, self.variables) or self.variables[0]
                figure = (f"case {r['case']}: max |d{v}| {r.get(f'max_{v}') or 0:.3g} "
                          f"(allowance {r.get(f'allowance_{v}') or 0:.3g})")
            rows.append(f"<tr><td>{html.escape(p)}{' (gated)' if p in self.gated else ''}</td>"
                        f"<td>{html.escape(', '.join(f'{c} {v}' for v, c in counts.items()))}</td>"
                        f"<td>{html.escape(figure)}</td></tr>")
        return (f"<p><b>Run</b> {html.escape(self.mechanism)}: "
                f"{'consistent' if self.consistent else 'not consistent'} (exit {self.exit_code})"
                f"; run_dir {html.escape(str(self.run_dir))}</p><table><tr><th>pair</th>"
                f"<th>verdicts</th><th>worst case</th></tr>{''.join(rows)}</table>")


def read_run(run_dir) -> Run:
    """A stored validate run read back from its directory (summary.json, cases.csv)."""
    import json
    run_dir = Path(run_dir)
    summary = json.loads((run_dir / "summary.json").read_text())
    code = summary.get("exit_code", 1)
    if summary.get("interrupted"):
        code = 130
    return Run(summary, read_cases(run_dir), code, run_dir)


@dataclass(frozen=True)
class PowerResult:
    """`harness power`: ``power`` is its ``--json`` content: {parameter: {"+": smallest
    relative error flagged (a fraction; None if none up to 50 %), "-": ..., "ladder":
    {share flagged at 0.01, 0.1, 1 and 10 %}}}; ``document`` power.json whole; ``run_dir``
    its directory; ``unconfirmed`` the thresholds the linear prediction missed
    (``"Ra+"``); ``exit_code`` 0, or 130 when interrupted."""

    power: dict
    document: dict
    run_dir: Path
    unconfirmed: list = field(default_factory=list)
    exit_code: int = 0


@dataclass(frozen=True)
class RoaResult:
    """`harness roa`: ``roa`` is its ``--json`` content (``plane``, ``rays``, ``models``:
    per model the boundary amplitude along each ray in units of the region's half-widths
    and the area, ``disagreement``, ``horizon`` in s, ``scales``, ``tolerance`` the
    bisection's resolution, ``s_max``, ``cap``, ``cap_reason``,
    ``area_is_lower_bound``, ``interrupted``); ``document`` roa.json; ``run_dir``."""

    roa: dict
    document: dict
    run_dir: Path
    exit_code: int = 0


@dataclass(frozen=True)
class FitResult:
    """`harness fit`: ``fit`` is its ``--json`` content (fit.json: the parameters'
    estimates and standard errors, correlations, chi^2, ``converged``, ``run_dir``);
    ``converged``; ``exit_code`` 0 converged, 1 not (returned, not raised)."""

    fit: dict
    run_dir: Path
    converged: bool
    exit_code: int


@dataclass(frozen=True)
class TuneResult:
    """`harness tune`: ``tune`` is its ``--json`` content (tune.json: ``settings`` the
    chosen MuJoCo settings, ``cost_s_per_simulated_s``, ``discrepancy`` per unit,
    ``margin``, ``tuned_mjcf``, ``front`` the Pareto front per integrator, the cheapest
    rejected neighbour, the re-validation, ``run_dir``); ``tuned_mjcf`` the written file
    (None when no setting meets the tolerance); ``exit_code`` 1 when none does or the
    tuned file fails its re-validation, else 0 (returned, not raised)."""

    tune: dict
    run_dir: Path
    tuned_mjcf: Path | None
    exit_code: int


@dataclass(frozen=True)
class CompareResult:
    """`harness compare`: ``comparison`` is its ``--json`` content (``run_a``, ``run_b``,
    ``factor``, ``rows_compared``, ``verdict_changed``, ``discrepancy_grew``,
    ``discrepancy_shrank``, ``regressions``, ``improvements``: lists of changes, each with
    ``case``, ``pair``, ``kind`` (``verdict``, ``grew``, ``shrank``), ``verdict_a``,
    ``verdict_b``, ``variable``, ``max_a``, ``max_b`` (in the variable's unit), ``ratio``,
    ``direction``; ``changed``, ``regressed``, ``strict``, ``exit_code``, ``matched_by``,
    ``mechanism_a``, ``mechanism_b``, ``warnings``); ``regressions`` and ``improvements``
    as in it; ``exit_code`` 1 on regressions (any change with ``strict``), else 0
    (returned, not raised)."""

    comparison: dict
    regressions: list
    improvements: list
    warnings: list
    exit_code: int


@dataclass(frozen=True)
class DesignResult:
    """`harness design`: ``design`` is its ``--json`` content (equilibrium, first
    approximation, controllability, LQR gain, closed-loop eigenvalues in 1/s)."""

    design: dict


@dataclass(frozen=True)
class SensorsResult:
    """`harness sensors`: ``sensors`` is its ``--json`` content (``subsets``, each its
    sensors, ``observable``, ``detectable``, ``margin``, ``visibility`` per mode;
    ``minimal``, ``minimal_detectable``, ``eigenvalues`` as [re, im] in 1/s)."""

    sensors: dict


@dataclass(frozen=True)
class ParamsResult:
    """`harness params`: ``values`` {field: value in its unit}, ``units`` {field: unit},
    ``label`` the preset's name or the file's path, ``toml`` the text ``--toml`` prints."""

    values: dict
    units: dict
    label: str
    toml: str

