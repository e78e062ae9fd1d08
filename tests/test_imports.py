"""The shape of the house: the flight software never sees the truth.

``gnc/`` imports neither ``sim`` nor ``design``; ``sysid/`` imports none of ``sim``, ``gnc``,
``design``; ``design/`` never imports ``sim`` (its CLI alone may read a vehicle TOML through
``gnc``). Checked on the source (every import statement, at any depth) and at run time (a
fresh interpreter importing every module of a package loads none of the forbidden ones).
"""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FORBIDDEN = {"gnc": {"sim", "design"}, "sysid": {"sim", "gnc", "design"}, "design": {"sim"}}
# design's CLI (main) reads a vehicle TOML with gnc; its library API takes arrays.
CLI_ONLY = {("design", "gnc"): {"main", "_cli_vehicle_moment_arms"}}


def _imports(path: Path):
    tree = ast.parse(path.read_text())
    parents = {}
    for node in ast.walk(tree):
        for child in ast.iter_child_nodes(node):
            parents[child] = node
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        else:
            continue
        func = node
        while func in parents and not isinstance(func, ast.FunctionDef):
            func = parents[func]
        yield [n.split(".")[0] for n in names], getattr(func, "name", None), node.lineno


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_no_forbidden_import_in_the_source(package):
    bad = []
    for path in sorted((ROOT / package).rglob("*.py")):
        for tops, func, line in _imports(path):
            for top in tops:
                if top in FORBIDDEN[package] and func not in CLI_ONLY.get((package, top), ()):
                    bad.append(f"{path.relative_to(ROOT)}:{line} imports {top}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_importing_a_package_loads_nothing_forbidden(package):
    mods = [".".join(p.relative_to(ROOT).with_suffix("").parts)
            for p in sorted((ROOT / package).rglob("*.py"))]
    mods = [m.removesuffix(".__init__") for m in mods if not m.endswith("__main__")]
    forbidden = sorted(FORBIDDEN[package])
    code = ("import sys, importlib\n"
            f"for m in {mods!r}: importlib.import_module(m)\n"
            "tops = {n.split('.')[0] for n in sys.modules}\n"
            f"print(','.join(sorted(tops & set({forbidden!r}))))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "", f"importing {package} loaded {out.stdout.strip()}"
