"""The tree as a map: the import contract (pyproject.toml, lint-imports) holds and catches an
upward import planted in a copy of the tree; no import cycle between modules, function-level
imports included; no module over 500 lines and no function over 60 outside the tests; the
README's module map names every package of the tree, and docs/modules.md every module."""

from __future__ import annotations

import ast
import re
import shutil
import subprocess
import sys
from pathlib import Path

import grimp
import pytest
from helpers import ROOT

PACKAGES = ("analysis", "service")
MAX_MODULE_LINES = 500
MAX_FUNCTION_LINES = 60
LINT_IMPORTS = Path(sys.executable).parent / "lint-imports"


def _modules() -> list[Path]:
    return sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py") if "__pycache__" not in p.parts)


def _lint_imports(root: Path) -> subprocess.CompletedProcess:
    env = {"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin"}
    return subprocess.run(
        [str(LINT_IMPORTS), "--no-cache"], cwd=root, capture_output=True, text=True, env=env, timeout=300
    )


def test_the_import_contract_holds():
    res = _lint_imports(ROOT)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-2000:]
    assert "0 broken" in res.stdout


@pytest.mark.parametrize(
    "module, planted, contract",
    [
        ("analysis/fit/moments.py", "import analysis.pipeline", "the analysis's stages depend in the order they run"),
        ("analysis/core/geometry.py", "import service.store", "analysis never imports service"),
        ("service/export/colours.py", "import service.api.deps", "the service's parts"),
        ("service/api/routes/jobs.py", "import service.runs.runner", "the API never imports the worker's code"),
    ],
)
def test_the_import_contract_catches_an_upward_import(tmp_path, module, planted, contract):
    """A copy of the tree with one import that points the wrong way (at the end of a module,
    as a function-level import would be): lint-imports fails and names the contract."""
    for name in (*PACKAGES, "pyproject.toml"):
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, tmp_path / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy(src, tmp_path / name)
    target = tmp_path / module
    target.write_text(target.read_text() + f"\n\ndef _planted():\n    {planted}  # noqa\n")
    res = _lint_imports(tmp_path)
    assert res.returncode != 0, res.stdout[-2000:]
    assert "BROKEN" in res.stdout and contract in res.stdout, res.stdout[-3000:]


def _cycles(graph) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan, iterative)."""
    nodes = sorted(graph.modules)
    index, low, on, stack, out, counter = {}, {}, set(), [], [], [0]
    for root in nodes:
        if root in index:
            continue
        work = [(root, iter(sorted(graph.find_modules_directly_imported_by(root))))]
        index[root] = low[root] = counter[0]
        counter[0] += 1
        stack.append(root)
        on.add(root)
        while work:
            node, it = work[-1]
            child = next(it, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = counter[0]
                    counter[0] += 1
                    stack.append(child)
                    on.add(child)
                    work.append((child, iter(sorted(graph.find_modules_directly_imported_by(child)))))
                elif child in on:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                comp = []
                while True:
                    m = stack.pop()
                    on.discard(m)
                    comp.append(m)
                    if m == node:
                        break
                if len(comp) > 1:
                    out.append(sorted(comp))
    return out


def test_no_import_cycle_between_modules():
    """Every import counts, those inside functions too (grimp reads them all); a package and
    its own modules count as modules of their own."""
    graph = grimp.build_graph(*PACKAGES)
    assert _cycles(graph) == []


def test_a_planted_cycle_is_found():
    graph = grimp.build_graph(*PACKAGES)
    graph.add_import(importer="analysis.core.geometry", imported="analysis.fit.moments")
    graph.add_import(importer="analysis.fit.moments", imported="analysis.core.geometry")
    assert ["analysis.core.geometry", "analysis.fit.moments"] in _cycles(graph)


def _long_functions(path: Path) -> list[str]:
    tree = ast.parse(path.read_text())
    return [
        f"{path.relative_to(ROOT)}:{n.lineno} {n.name} ({n.end_lineno - n.lineno + 1} lines)"
        for n in ast.walk(tree)
        if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)) and n.end_lineno - n.lineno + 1 > MAX_FUNCTION_LINES
    ]


def test_modules_and_functions_are_short():
    long_modules = [
        f"{p.relative_to(ROOT)} ({n} lines)" for p in _modules() if (n := p.read_text().count("\n")) > MAX_MODULE_LINES
    ]
    long_functions = [f for p in _modules() for f in _long_functions(p)]
    assert long_modules == [] and long_functions == [], (long_modules, long_functions)


MAP_BEGIN, MAP_END = "<!-- module map -->", "<!-- /module map -->"


def _packages() -> set[str]:
    """Every package of the tree (a folder with an __init__.py), as 'analysis/io/'."""
    return {f"{p.parent.relative_to(ROOT)}/" for p in _modules() if p.name == "__init__.py"}


def test_readme_module_map_names_every_package():
    text = (ROOT / "README.md").read_text()
    assert MAP_BEGIN in text and MAP_END in text, "the README has no module map"
    block = text.split(MAP_BEGIN, 1)[1].split(MAP_END, 1)[0]
    named = set(re.findall(r"`((?:analysis|service)/[\w/]*?/?)`", block))
    named_packages = {n for n in named if n.endswith("/")}
    assert named_packages == _packages(), (sorted(_packages() - named_packages), sorted(named_packages - _packages()))
    for name in named:
        assert (ROOT / name).exists(), f"the README's module map names {name}, which is not in the tree"


def test_docs_modules_is_the_tree():
    """docs/modules.md is generated from the modules' docstrings (scripts/module_map.py): it
    names every module, and nothing that is not one."""
    res = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "module_map.py"), "--check"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stdout + res.stderr


def test_the_api_process_does_not_load_the_compiled_kernels():
    """The API serves uploads and pages; numba and LLVM (~70 MB resident) load in the processes
    that analyse. A module-level import of a compiled kernel on the API's import path (the text
    readers' fast path was one) would load them into every API process."""
    code = "import sys, service.api.app; sys.exit(1 if 'numba' in sys.modules or 'llvmlite' in sys.modules else 0)"
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:] or "numba was imported by service.api.app"
