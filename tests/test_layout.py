"""The boundary between what every mechanism shares and what one mechanism brings.

`harness/*.py` is the shared harness; a mechanism's own code lives under
`harness/mechanisms/<name>`. The shared modules must not depend on the Ball-and-Beam's
pipeline: importing them (and running a generic mechanism's validate through them)
loads nothing of `harness.mechanisms.ballbeam` but its declaration, which the registry
imports to list it.
"""

import subprocess
import sys
from pathlib import Path

import harness

SHARED = sorted(p.stem for p in Path(harness.__file__).parent.glob("*.py")
                if p.stem not in ("__init__",))


def _loaded_after(code: str) -> set[str]:
    out = subprocess.run([sys.executable, "-c", code + "\nimport sys\nprint('\\n'.join(sorted("
                          "m for m in sys.modules if m.startswith('harness.mechanisms.'))))"],
                         capture_output=True, text=True, check=True)
    return set(out.stdout.split())


def test_shared_modules_do_not_import_the_ball_and_beams_pipeline():
    assert {"cli", "commands", "comparison", "logs", "outputs", "runs", "validate"} <= set(SHARED)
    loaded = _loaded_after("\n".join(f"import harness.{m}" for m in SHARED))
    assert not any(m.startswith("harness.mechanisms.ballbeam") for m in loaded), loaded


def test_a_generic_validate_loads_only_the_stands_declaration():
    """Andrews' squeezer, validated end to end through the shared modules (two cases, a
    few steps): of the Ball-and-Beam only its declaration is imported, by the registry."""
    loaded = _loaded_after(
        "from harness.mechanisms import get_mechanism\n"
        "from harness import validate\n"
        "m = get_mechanism('andrews')\n"
        "r = validate.run(validate.SweepConfig(mechanism=m, params=m.preset(), "
        "params_label='t', cases=2, duration=2e-4, sample_period=1e-4, nthread=1))\n"
        "assert set(r.pairs) == {'mujoco~redundant', 'mujoco~multipliers', "
        "'redundant~multipliers'}")
    assert {m for m in loaded if m.startswith("harness.mechanisms.ballbeam")} \
        == {"harness.mechanisms.ballbeam"}, loaded


def test_no_shared_module_imports_the_stands_code_even_inside_a_function():
    """The same boundary for imports made late (inside functions), read from the source."""
    import ast
    found = []
    for stem in SHARED:
        path = Path(harness.__file__).parent / f"{stem}.py"
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                module = ("harness." * (node.level > 0)) + (node.module or "") \
                    if node.level <= 1 else "harness.?"
                names = [f"{module}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            found += [f"{stem}.py:{node.lineno}: {n}" for n in names if "ballbeam" in n]
    assert not found, found
