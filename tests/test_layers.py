"""The architecture, checked: imports go one way, modules and functions stay small.

Layers, bottom to top (docs/architecture.md): 1 control maths, 2 run record / channels /
MCAP / link, 3 processes, 4 readers, 5 applications. A module may import its own layer
and those below, with two narrowings: the control maths imports only numpy, scipy and
the standard library, and the readers (``replay``) never import ``sim``. Every import
counts, the lazy ones inside functions included (the real import graph).
"""

from __future__ import annotations

import ast
import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
#: Package -> its folder: the design card's top-level folders sim/ and replay/ are the
#: subpackages auvlog.sim and auvlog.replay (pyproject.toml ``package-dir``).
FOLDERS = {"auvlog": "auvlog", "auvlog.sim": "sim", "auvlog.replay": "replay"}
#: The folders' own names, which nothing may import as top-level packages.
BARE = ("sim", "replay")

#: (module or package, layer), most specific first.
LAYERS: tuple[tuple[str, int], ...] = (
    ("auvlog.cli", 5),
    ("auvlog.__main__", 5),
    ("auvlog.campaign", 5),
    ("auvlog.sim.processes", 3),
    ("auvlog.sim.vehicles", 1),
    ("auvlog.sim.control", 1),
    ("auvlog.sim", 1),
    ("auvlog.replay", 4),
    ("auvlog", 2),
)
NAMES = {1: "control maths", 2: "run record/channels/link", 3: "processes", 4: "readers",
         5: "applications"}
#: Third-party packages the control maths may use (besides the standard library).
MATHS_THIRD_PARTY = {"numpy", "scipy"}
MAX_MODULE_LINES = 500
MAX_FUNCTION_LINES = 80


def layer_of(module: str) -> int | None:
    for prefix, layer in LAYERS:
        if module == prefix or module.startswith(prefix + "."):
            return layer
    return None


def path_of(module: str) -> Path:
    """The file a module name would be, through FOLDERS (without the .py suffix)."""
    for pkg, folder in sorted(FOLDERS.items(), key=lambda kv: -len(kv[0])):
        if module == pkg or module.startswith(pkg + "."):
            return ROOT / folder / Path(*module[len(pkg) + 1:].split(".") or ["."])
    return ROOT / Path(*module.split("."))


def modules() -> dict[str, Path]:
    out = {}
    for pkg, folder in FOLDERS.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            if "proto" in path.parts and path.name.endswith("_pb2.py"):
                continue
            rel = path.relative_to(ROOT / folder).with_suffix("")
            parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
            if pkg == "auvlog" and parts and parts[0] in BARE:
                continue
            out[".".join((pkg, *parts))] = path
    return out


def imports(path: Path, module: str) -> list[tuple[int, str]]:
    """(line, imported module) of every import in the file, lazy ones included."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = []
    pkg = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                base = ".".join([*up, base] if base else up)
            out.append((node.lineno, base))
            # ``from pkg import module`` imports the module too
            out += [(node.lineno, f"{base}.{a.name}") for a in node.names
                    if layer_of(f"{base}.{a.name}") is not None
                    and path_of(f"{base}.{a.name}").with_suffix(".py").exists()]
    return out


def violations() -> list[str]:
    found = []
    for module, path in modules().items():
        mine = layer_of(module)
        if mine is None:
            found.append(f"{module}: in no layer (add it to tests/test_layers.py LAYERS)")
            continue
        for line, target in imports(path, module):
            top = target.partition(".")[0]
            where = f"{path.relative_to(ROOT)}:{line}"
            if top in BARE:
                found.append(f"{where}: {module} imports {target}: the package is "
                             f"auvlog.{target}")
            elif top == "auvlog":
                theirs = layer_of(target)
                if theirs is None:
                    continue
                if theirs > mine:
                    found.append(f"{where}: {module} (layer {mine}, {NAMES[mine]}) imports "
                                 f"{target} (layer {theirs}, {NAMES[theirs]}): upward")
                elif mine == 4 and (target + ".").startswith("auvlog.sim."):
                    found.append(f"{where}: {module} (a reader) imports {target}: replay "
                                 "reads runs through the run record, never sim")
            elif mine == 1 and top not in MATHS_THIRD_PARTY \
                    and top not in sys.stdlib_module_names and top != "__future__":
                found.append(f"{where}: {module} (control maths) imports {target}: only "
                             "numpy, scipy and the standard library")
    return found


def test_imports_only_go_down_the_layers():
    assert violations() == []


def test_the_layer_check_catches_an_upward_import(tmp_path, monkeypatch):
    """The check itself: a maths module importing the link, a reader importing sim, and
    a folder's bare name imported as a top-level package."""
    fake = tmp_path / "sim"
    for sub in ("vehicles", "control"):
        (fake / sub).mkdir(parents=True)
    (fake / "vehicles" / "model.py").write_text("def f():\n    from auvlog.link import Link\n")
    (fake / "control" / "smc.py").write_text("import pymavlink\n")
    rep = tmp_path / "replay"
    rep.mkdir()
    (rep / "metrics.py").write_text("from auvlog.sim.vehicles.model import Plant\n")
    (rep / "runs.py").write_text("import replay.metrics\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    got = violations()
    assert any("auvlog.sim.vehicles.model (layer 1" in v and "auvlog.link" in v for v in got)
    assert any("auvlog.sim.control.smc (control maths) imports pymavlink" in v for v in got)
    assert any("auvlog.replay.metrics (a reader) imports auvlog.sim.vehicles.model" in v
               for v in got)
    assert any("imports replay.metrics: the package is auvlog.replay.metrics" in v for v in got)


def _long_functions(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    return [f"{path.relative_to(ROOT)}:{n.lineno} {n.name} ({n.end_lineno - n.lineno + 1})"
            for n in ast.walk(tree)
            if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)
            and n.end_lineno - n.lineno + 1 > MAX_FUNCTION_LINES]


def package_of(module: str) -> str:
    return max((p for p in FOLDERS if (module + ".").startswith(p + ".")), key=len)


@pytest.mark.parametrize("package", FOLDERS)
def test_no_god_modules_and_no_long_functions(package):
    paths = [p for m, p in modules().items() if package_of(m) == package]
    big = [f"{p.relative_to(ROOT)} ({n})" for p in paths
           if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_MODULE_LINES]
    long = [f for p in paths for f in _long_functions(p)]
    assert big == [] and long == []


def test_the_wheel_lists_every_package_and_claims_no_bare_names():
    """pyproject.toml's explicit package list: every folder with an ``__init__.py``, under
    its ``auvlog.`` name, and never ``sim`` or ``replay`` at the top of site-packages."""
    import tomllib

    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]
    listed = set(cfg["setuptools"]["packages"])
    found = {m for m, p in modules().items() if p.name == "__init__.py"}
    assert listed == found
    assert cfg["setuptools"]["package-dir"] == {k: v for k, v in FOLDERS.items() if k != v}


def test_make_mutate_names_modules_and_tests_that_exist():
    """Each ``MUT_<name> = module|tests`` line of the Makefile (docs/testing.md) points at a
    module and at test files of this layout, and ``MUTATE`` runs every one of them (the
    sim/ layering moved every module once: a stale path mutates nothing)."""
    import re
    import shlex

    root = ROOT
    text = (root / "Makefile").read_text()
    specs = dict(re.findall(r"(?m)^MUT_(\w+) = (.+)$", text))
    assert len(specs) >= 9, specs
    default = re.search(r"(?m)^MUTATE \?= (.+)$", text).group(1).split()
    assert default == list(specs)
    for name, spec in specs.items():
        module, tests = spec.split("|")
        assert (root / module).is_file(), (name, module)
        files = [t for t in shlex.split(tests) if t.startswith("tests/")]
        assert files and all((root / f).is_file() for f in files), (name, files)


@pytest.mark.parametrize("rc, mutated, want_rc, logged", [
    (0, True, 0, False),   # the tests pass: survived
    (1, True, 1, False),   # a test failed: the only kill
    (2, True, 0, True),    # collection error (a broken import): an error, logged
    (4, True, 0, True),    # conftest import error: the same
    (2, False, 2, False),  # the baseline run (no MODULE.bak) fails as pytest did
    ("hang", True, 0, True),  # past MUTATE_TIMEOUT_S: killed, exit 124 logged
])
def test_the_mutation_runner_counts_only_a_failed_test_as_a_kill(tmp_path, rc, mutated,
                                                                 want_rc, logged):
    """bench/mutate_runner.sh, mutmut's test command in ``make mutate``: mutmut 2.5 takes
    exit 1 as killed and any other as survived, so pytest's 1 passes through, and any
    other failing exit is written to the errors file with the mutant's diff (MODULE.bak
    vs MODULE) and exits 0: listed as survived and counted by the recipe, never a kill."""
    import subprocess

    mod = tmp_path / "m.py"
    mod.write_text("x = 1\n")
    if mutated:
        (tmp_path / "m.py.bak").write_text("x = 0\n")
    errors = tmp_path / "errors.txt"
    cmd = ["sleep", "60"] if rc == "hang" else ["sh", "-c", f"exit {rc}"]
    run = subprocess.run(["sh", str(ROOT / "bench" / "mutate_runner.sh"), str(mod),
                          str(errors), *cmd], capture_output=True, timeout=50,
                         env={**os.environ, "MUTATE_TIMEOUT_S": "1"})
    assert run.returncode == want_rc
    if logged:
        text = errors.read_text()
        code = 124 if rc == "hang" else rc
        assert text.startswith(f"=== pytest exit {code} (an error, not a kill)\n")
        assert "-x = 0\n+x = 1\n" in text
    else:
        assert not errors.exists()
