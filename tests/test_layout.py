"""The package's shape (docs/layout.md): the folders follow the data flow, no import goes back
up it, and no module name is in two folders."""

from __future__ import annotations

import ast
import collections
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"
#: The data flow, lowest first: a module may import only from its own unit or one before it.
#: Entry points (``__main__`` modules, ``src.run``, the config helpers and any module run as
#: a script) form the top unit, ``cli``.
LAYERS = (
    ("src", "settings", "keys", "files", "progress", "runtime", "lifetime", "provenance"),
    ("problems",),
    ("control",),
    ("data",),
    ("models",),
    ("training",),
    ("simulation",),
    ("certification",),
    ("evaluation",),
    ("sampling",),
    ("tracking",),
    ("trial",),
    ("analysis",),
    ("cli", "plugins"),
)
LEVEL = {unit: level for level, units in enumerate(LAYERS) for unit in units}
#: Names that every package may have (a registry names its package's kinds by name).
SHARED_NAMES = {"__init__.py", "__main__.py", "base.py", "registry.py"}


def _modules() -> dict[str, Path]:
    modules = {}
    for path in SRC.rglob("*.py"):
        parts = path.relative_to(SRC.parent).with_suffix("").parts
        modules[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return modules


def _unit(module: str, paths: dict[str, Path]) -> str:
    path = paths.get(module)
    script = path is not None and '__name__ == "__main__"' in path.read_text()
    if module.endswith(".__main__") or module in ("src.run", "src.config", "src.schema") or script:
        return "cli"
    return module.split(".")[1] if module.count(".") else "src"


def _imports() -> list[tuple[str, str]]:
    """``(importer, imported)`` module pairs of ``src``, imports inside functions included."""
    pairs = []
    for module, path in _modules().items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("src."):
                pairs.append((module, node.module))
            elif isinstance(node, ast.Import):
                pairs += [(module, a.name) for a in node.names if a.name.startswith("src.")]
    return pairs


def test_no_import_goes_back_up_the_data_flow():
    paths = _modules()
    units = {_unit(module, paths) for module in paths}
    assert units <= set(LEVEL), f"units missing from LAYERS: {units - set(LEVEL)}"
    back = sorted(
        f"{a} -> {b}" for a, b in _imports() if LEVEL[_unit(b, paths)] > LEVEL[_unit(a, paths)]
    )
    assert not back, "imports back up the data flow:\n" + "\n".join(back)


def test_no_module_name_is_in_two_folders():
    folders = collections.defaultdict(list)
    for path in SRC.rglob("*.py"):
        folders[path.name].append(str(path.parent.relative_to(SRC.parent)))
    twice = {name: where for name, where in folders.items() if len(where) > 1}
    assert set(twice) <= SHARED_NAMES, twice
