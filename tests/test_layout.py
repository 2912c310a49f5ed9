"""The structure the code keeps: layers that import one way, no import cycle, one home per
mechanism, no mechanism named in shared code.

The layers are a contract of import-linter's (pyproject.toml, ``[tool.importlinter]``):
from the top, the command line and the viewer, the Python API, the outputs, the studies,
the pipeline, the core, the declarations, the engine. These tests run it, check that every
module has exactly one layer there, and that no import cycle exists at all, counting the
imports made inside functions (grimp reads every import statement of a module).
"""

from __future__ import annotations

import ast
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import grimp
import pytest

import harness
from harness.mechanisms import DEFAULT_MECHANISM, mechanism_names

ROOT = Path(harness.__file__).resolve().parent.parent
PACKAGES = ("harness", "reduced_model")


@pytest.fixture(scope="module")
def graph():
    return grimp.build_graph(*PACKAGES, cache_dir=None)


def _layers() -> list[list[str]]:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    contract = next(c for c in config["contracts"] if c["type"] == "layers")
    return [[m.strip().strip("()") for m in re.split(r"[:|]", layer)]
            for layer in contract["layers"]]


def test_the_layers_contract_holds():
    """import-linter itself, on the project's configuration: every contract kept."""
    proc = subprocess.run([sys.executable, "-c", "import sys; from importlinter.cli import "
                           "lint_imports; sys.exit(lint_imports(no_logo=True, no_cache=True))"],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "0 broken" in proc.stdout, proc.stdout


def test_every_module_has_exactly_one_layer(graph):
    layers = _layers()
    missing, twice = [], []
    for module in sorted(graph.modules):
        if module in PACKAGES:
            continue
        homes = [k for k, layer in enumerate(layers)
                 if any(module == m or module.startswith(m + ".") for m in layer)]
        if not homes:
            missing.append(module)
        elif len(homes) > 1:
            twice.append(module)
    assert not missing and not twice, (missing, twice)


def test_the_top_packages_import_nothing(graph):
    """harness/__init__.py and reduced_model/__init__.py are in no layer: they import
    nothing, so importing a package costs nothing and crosses no layer."""
    for package in PACKAGES:
        assert not graph.find_modules_directly_imported_by(package), package


def _cycles(graph) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan's algorithm)."""
    index, low, on, stack, out = {}, {}, set(), [], []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.find_modules_directly_imported_by(v):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))
    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for module in sorted(graph.modules):
        if module not in index:
            visit(module)
    return out


def test_no_import_cycle_anywhere(graph):
    assert _cycles(graph) == []


def test_the_cycle_finder_sees_a_cycle(tmp_path, monkeypatch):
    """The check above can fail: two modules importing each other inside functions are
    found."""
    pkg = tmp_path / "cyclic_pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("def f():\n    from . import b\n")
    (pkg / "b.py").write_text("def g():\n    from .a import f\n")
    monkeypatch.syspath_prepend(tmp_path)          # a package of the test's own
    found = _cycles(grimp.build_graph("cyclic_pkg", cache_dir=None))
    assert found == [["cyclic_pkg.a", "cyclic_pkg.b"]]


# ----------------------------------------------------------------------------- mechanisms
BUILTIN = mechanism_names(joined=("builtin",))


def test_every_builtin_has_one_home_per_layer():
    """A built-in mechanism is one stem in each layer: its engine statement, its
    declaration, its MJCF and its test reference."""
    assert set(BUILTIN) >= {"ballbeam", "andrews", "fivebar"}
    for name in BUILTIN:
        for path in (f"reduced_model/mechanisms/{name}.py", f"harness/mechanisms/{name}.py",
                     f"mjcf/{name}.xml", f"tests/references/{name}.py"):
            assert (ROOT / path).is_file(), path


def _shared_sources() -> list[Path]:
    own = {ROOT / "harness" / "mechanisms" / f"{n}.py" for n in BUILTIN}
    own |= {ROOT / "reduced_model" / "mechanisms" / f"{n}.py" for n in BUILTIN}
    return sorted(p for package in PACKAGES for p in (ROOT / package).rglob("*.py")
                  if p not in own)


def _docstrings(tree) -> set[int]:
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                out.add(id(body[0].value))
    return out


#: The constants that may name one: the default of a command that names none, and the
#: project's distribution (named after the paper's stand).
EXEMPT = ("DEFAULT_MECHANISM", "DISTRIBUTION")


def mechanism_names_in(path: Path, names) -> list[str]:
    """Where the code of `path` (not its docstrings and comments) names one of `names`: a
    string holding it as a word, an identifier, an imported module."""
    tree = ast.parse(path.read_text())
    docs = _docstrings(tree)
    exempt = {id(node.value) for node in ast.walk(tree) if isinstance(node, ast.Assign)
              and any(isinstance(t, ast.Name) and t.id in EXEMPT for t in node.targets)}
    word = re.compile(r"(?<![A-Za-z0-9_])(" + "|".join(map(re.escape, names))
                      + r")(?![A-Za-z0-9_])")
    found = []
    for node in ast.walk(tree):
        text = None
        if (isinstance(node, ast.Constant) and isinstance(node.value, str)
                and id(node) not in docs and id(node) not in exempt):
            text = node.value
        elif isinstance(node, ast.Name):
            text = node.id
        elif isinstance(node, ast.Attribute):
            text = node.attr
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            text = " ".join([getattr(node, "module", None) or ""]
                            + [a.name.replace(".", " ") for a in node.names]).replace(".", " ")
        if text and word.search(text):
            found.append(f"{path.relative_to(ROOT)}:{node.lineno}: {text!r}")
    return found


def test_no_shared_module_names_a_mechanism():
    """Everything but a built-in's own declaration and statement is shared by every
    mechanism: none of it names one (the registry finds the declarations; the default
    is one constant)."""
    found = [hit for path in _shared_sources() for hit in mechanism_names_in(path, BUILTIN)]
    assert not found, found


def test_the_name_check_sees_a_name(tmp_path):
    """The check above can fail: a comparison with a name, an import, an attribute."""
    code = tmp_path / "shared.py"
    code.write_text('"""about the ballbeam stand (a docstring: allowed)."""\n'
                    'from reduced_model.mechanisms import fivebar\n'
                    'DEFAULT_MECHANISM = "ballbeam"\n'
                    'def f(m):\n    return m.name == "andrews" or m.fivebar\n')
    global ROOT
    saved, ROOT = ROOT, tmp_path
    try:
        hits = mechanism_names_in(code, BUILTIN)
    finally:
        ROOT = saved
    assert [h.split(":")[1] for h in hits] == ["2", "5", "5"], hits


def test_the_default_mechanism_is_registered():
    assert DEFAULT_MECHANISM in mechanism_names()


def test_no_importer_module_is_over_900_lines():
    sizes = {p.name: len(p.read_text().splitlines())
             for p in (ROOT / "reduced_model" / "mjcf").glob("*.py")}
    assert sizes and max(sizes.values()) <= 900, sizes


def _project_modules(graph) -> set[str]:
    return set(graph.modules)


def private_names_used(path: Path, modules: set[str], package: str) -> list[str]:
    """Where `path` (module of `package`) takes another project module's ``_private``
    name: ``from mod import _x``, or ``mod._x`` on an imported project module."""
    tree = ast.parse(path.read_text())
    found, imported = [], {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module != "__future__":
            base = node.module or ""
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(parts + ([base] if base else []))
            for alias in node.names:
                target = f"{base}.{alias.name}"
                if target in modules:          # a module imported by name
                    imported[alias.asname or alias.name] = target
                elif alias.name.startswith("_") and not alias.name.startswith("__"):
                    found.append(f"{path.relative_to(ROOT)}:{node.lineno}: {target}")
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name in modules:
                    imported[alias.asname or alias.name.split(".")[0]] = alias.name
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                and node.value.id in imported and node.attr.startswith("_")
                and not node.attr.startswith("__")):
            found.append(f"{path.relative_to(ROOT)}:{node.lineno}: {node.value.id}.{node.attr}")
    return found


def test_no_module_takes_another_modules_private_name(graph):
    modules = _project_modules(graph)
    found = []
    for path in sorted(p for package in PACKAGES for p in (ROOT / package).rglob("*.py")):
        module = ".".join(path.relative_to(ROOT).with_suffix("").parts)
        package = module.removesuffix(".__init__") if path.name == "__init__.py" else \
            module.rsplit(".", 1)[0]
        found += private_names_used(path, modules, package)
    assert not found, found


def test_the_private_name_check_sees_one(tmp_path):
    """The check above can fail: a private name imported, and one read off a module."""
    code = tmp_path / "user.py"
    code.write_text("from .scene import Scene, _rotate\nfrom .. import control\n"
                    "x = control._design\n")
    global ROOT
    saved, ROOT = ROOT, tmp_path
    try:
        hits = private_names_used(code, {"harness.outputs.scene", "harness.control"},
                                  "harness.outputs")
    finally:
        ROOT = saved
    assert [h.split(": ")[1] for h in hits] == ["harness.outputs.scene._rotate",
                                                "control._design"], hits
