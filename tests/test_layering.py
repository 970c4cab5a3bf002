"""The layer table of docs/architecture.md holds for every module: checked by parsing, nothing imported.

Each module of torchrl_fluid is mapped to its layer (its top-level package; the package's own
``__init__.py`` is the ``root`` layer), every import statement in it (module level or inside a
function, absolute or relative) is resolved, and an import of a layer or a third-party module its
row does not list is reported with the file, line and import.
"""
from __future__ import annotations

import ast
import re
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = "torchrl_fluid"
SOURCE = REPO / PACKAGE
DOC = REPO / "docs" / "architecture.md"
ROOT = "root"
#: Layers whose modules the doc describes by their parts rather than one by one.


@dataclass(frozen=True)
class Layer:
    name: str
    layers: frozenset  # the torchrl_fluid layers it may import
    third_party: frozenset  # the third-party top-level modules it may import


def read_layer_table(text: str) -> list[Layer]:
    """The rows of the doc's layer table for torchrl_fluid packages, in table order."""
    rows = []
    lines = iter(text.splitlines())
    for line in lines:
        if re.match(r"\|\s*layer\s*\|\s*package\s*\|\s*job\s*\|\s*may import\s*\|", line):
            break
    else:
        raise AssertionError("docs/architecture.md has no '| layer | package | job | may import |' table")
    next(lines)  # the |---| row
    for line in lines:
        if not line.startswith("|"):
            break
        name, package, _job, may = [c.strip() for c in line.strip().strip("|").split("|")]
        if not package.startswith(f"`{PACKAGE}"):
            continue  # recipes and configs: outside the package
        own, _, third = may.partition(";")
        rows.append(Layer(name, frozenset(re.findall(r"\w+", own)), frozenset(re.findall(r"\w+", third))))
    return rows


def layer_of(module: str) -> str:
    """The layer of a torchrl_fluid module name: its top-level package, or ``root``."""
    parts = module.split(".")
    if len(parts) > 1 and (SOURCE / parts[1] / "__init__.py").is_file():
        return parts[1]
    return ROOT


def module_name(path: Path) -> tuple[str, bool]:
    """(dotted module name, whether it is a package) of a file under the source tree."""
    rel = path.relative_to(SOURCE.parent).with_suffix("")
    parts = list(rel.parts)
    is_package = parts[-1] == "__init__"
    if is_package:
        parts = parts[:-1]
    return ".".join(parts), is_package


def imported_modules(source: str, module: str, is_package: bool):
    """Yields (line, dotted name) of every import in ``source``, relative ones made absolute.

    ``from X import a`` yields ``X.a`` when that is a module of torchrl_fluid (``from .. import
    envs``), else ``X``.
    """
    package = module if is_package else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")
                if node.level - 1 >= len(parts):
                    yield node.lineno, "." * node.level + (node.module or "")  # above the package: reported
                    continue
                base = ".".join(parts[: len(parts) - (node.level - 1)])
                base = f"{base}.{node.module}" if node.module else base
            else:
                base = node.module
            if base.split(".")[0] != PACKAGE:
                yield node.lineno, base
                continue
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                is_module = (SOURCE.parent / Path(*sub.split("."))).with_suffix(".py").is_file() or (
                    SOURCE.parent / Path(*sub.split(".")) / "__init__.py").is_file()
                yield node.lineno, sub if is_module else base


def check_module(source: str, module: str, is_package: bool, table: dict[str, Layer]) -> list[str]:
    """The imports of ``module`` (its ``source``) that its layer may not make, one line each."""
    own = layer_of(module)
    if own not in table:
        return [f"{module}: its layer {own!r} is not in the table of docs/architecture.md"]
    rules, problems = table[own], []
    for line, name in sorted(set(imported_modules(source, module, is_package))):
        top = name.split(".")[0]
        if top == PACKAGE:
            target = layer_of(name)
            if target != own and target not in rules.layers:
                problems.append(f"{module}:{line} imports {name} (layer {target}); layer {own} may import "
                                f"only {sorted(rules.layers)}")
        elif not top:
            problems.append(f"{module}:{line} imports {name}, above the {PACKAGE} package")
        elif top not in sys.stdlib_module_names and top not in rules.third_party:
            problems.append(f"{module}:{line} imports {name} (third-party); layer {own} may import only "
                            f"{sorted(rules.third_party)}")
    return problems


@pytest.fixture(scope="module")
def layers() -> list[Layer]:
    return read_layer_table(DOC.read_text())


@pytest.fixture(scope="module")
def table(layers) -> dict[str, Layer]:
    return {layer.name: layer for layer in layers}


def _modules():
    return sorted(SOURCE.rglob("*.py"))


def test_every_package_has_a_row_and_every_row_a_package(layers):
    packages = {p.parent.name for p in SOURCE.glob("*/__init__.py")} | {ROOT}
    assert {layer.name for layer in layers} == packages


def test_a_layer_imports_only_layers_above_it_in_the_table(layers):
    seen = set()
    for layer in layers:
        assert layer.layers <= seen, f"layer {layer.name} may import {sorted(layer.layers - seen)}, not above it"
        seen.add(layer.name)


def test_every_module_imports_only_what_its_layer_may(table):
    problems = []
    for path in _modules():
        module, is_package = module_name(path)
        problems += check_module(path.read_text(), module, is_package, table)
    assert not problems, "imports against docs/architecture.md:\n" + "\n".join(problems)


def test_every_module_is_named_in_the_architecture_doc():
    text = DOC.read_text()
    missing = [str(p.relative_to(SOURCE)) for p in _modules()
               if p.name != "__init__.py" and len(p.relative_to(SOURCE).parts) > 1 and f"`{p.relative_to(SOURCE).as_posix()}`" not in text]
    assert not missing, f"modules not named in docs/architecture.md: {missing}"


def test_the_check_reports_an_upward_import_inside_a_function(table):
    source = "import torch\n\n\ndef f():\n    from ..training import make_agent\n    return make_agent\n"
    problems = check_module(source, f"{PACKAGE}.sim.fake", False, table)
    assert len(problems) == 1
    assert problems[0].startswith(f"{PACKAGE}.sim.fake:5 imports {PACKAGE}.training (layer training)")


def test_the_check_resolves_relative_and_absolute_imports_to_their_layer(table):
    # in a package's __init__.py ``.`` is the package itself: from sim/__init__.py ``..envs`` is torchrl_fluid.envs
    problems = check_module("from ..envs import Scoop2D\n", f"{PACKAGE}.sim", True, table)
    assert problems and f"imports {PACKAGE}.envs (layer envs)" in problems[0]
    assert check_module(f"from {PACKAGE}.sim import SceneParams2D\nfrom .base import x\n",
                        f"{PACKAGE}.envs.fake", False, table) == []
    problems = check_module("from .. import training\n", f"{PACKAGE}.data.fake", False, table)
    assert problems and f"imports {PACKAGE}.training (layer training)" in problems[0]


@pytest.mark.parametrize("library", ["torchrl", "tensordict", "gymnasium", "hydra", "wandb"])
def test_the_check_reports_rl_libraries_in_the_simulator(table, library):
    problems = check_module(f"import math\nfrom {library}.x import y\n", f"{PACKAGE}.sim.core.fake", False, table)
    assert problems == [f"{PACKAGE}.sim.core.fake:2 imports {library}.x (third-party); layer sim may import only "
                        f"{sorted(table['sim'].third_party)}"]
