"""The dependency direction of the package, checked by parsing imports.

``sim`` may use ``sinks``: the simulator writes trial 0's control series and Rerun
recording with the very writers of ``vpcli analyze`` (so the two cannot drift apart),
and ``sinks`` never imports ``sim``, so no import runs back up. The simulator's own
entities and blueprint view (``sim/topdown.py``) stay in ``sim``; the Rerun sink takes
extra views from its caller and knows nothing of maps.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "vpcli"

# layer -> the vpcli modules it may import (prefixes)
ALLOWED = {
    "core": ("vpcli.core", "vpcli.config", "vpcli.errors", "vpcli.schema"),
    "sources": (
        "vpcli.sources",
        "vpcli.closing",
        "vpcli.core",
        "vpcli.config",
        "vpcli.errors",
        "vpcli.schema",
        "vpcli.limits",
        "vpcli.headers",
        "vpcli.mcap_budget",
    ),
    "sinks": (
        "vpcli.sinks",
        "vpcli.closing",
        "vpcli.core",
        "vpcli.config",
        "vpcli.csv_text",
        "vpcli.errors",
        "vpcli.schema",
        "vpcli.files",
        "vpcli.limits",
        "vpcli.headers",
        "vpcli.mcap_budget",
    ),
    "sim": (
        "vpcli.sim",
        "vpcli.sinks",
        "vpcli.closing",
        "vpcli.core",
        "vpcli.config",
        "vpcli.csv_text",
        "vpcli.errors",
        "vpcli.schema",
        "vpcli.files",
        "vpcli.limits",
        "vpcli.headers",
        "vpcli.run_folder",
    ),
}
FORBIDDEN_THIRD_PARTY = {
    "core": ("mcap", "rerun", "typer", "av", "rich", "foxglove_schemas_protobuf"),
}


def imports_of(path: Path) -> set[str]:
    """Return the absolute module names a file imports."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


@pytest.mark.parametrize("layer", sorted(ALLOWED))
def test_layer_imports_only_what_it_may(layer: str) -> None:
    bad = []
    for file in sorted((PACKAGE / layer).rglob("*.py")):
        for name in imports_of(file):
            # the package root itself (for __version__) is fine anywhere
            allowed = any(name == a or name.startswith(a + ".") for a in ALLOWED[layer])
            if name.startswith("vpcli.") and not allowed:
                bad.append(f"{file.relative_to(PACKAGE)} imports {name}")
            top = name.split(".")[0]
            if top in FORBIDDEN_THIRD_PARTY.get(layer, ()):
                bad.append(f"{file.relative_to(PACKAGE)} imports {name}")
    assert not bad, "\n".join(bad)


LIBRARY_MODULES = ("analysis.py", "api.py", "evaluation.py", "readers.py", "run.py")
"""The library around the core that the commands and ``import vpcli`` share."""


@pytest.mark.parametrize("name", LIBRARY_MODULES)
def test_the_library_does_not_use_the_terminal(name: str) -> None:
    """No typer or rich: the Python API must not parse options or draw to the terminal."""
    used = {n.split(".")[0] for n in imports_of(PACKAGE / name)}
    assert not used & {"typer", "rich"}, f"{name} imports {sorted(used & {'typer', 'rich'})}"
