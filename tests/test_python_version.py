"""requires-python, the targets of ruff and mypy, and the code agree on the oldest Python."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

from tests.test_architecture import PACKAGE, imports_of

PYPROJECT = Path(__file__).resolve().parents[1] / "pyproject.toml"

NEWER_STDLIB = {"tomllib": (3, 11), "wsgiref.types": (3, 11)}
"""Standard-library modules that came after Python 3.10, and the version that brought them."""


def _config() -> dict[str, object]:
    """The parsed pyproject.toml."""
    return tomllib.loads(PYPROJECT.read_text(encoding="utf-8"))


def oldest_python(config: dict[str, object]) -> tuple[int, int]:
    """The oldest Python ``requires-python`` admits, as (major, minor)."""
    spec = str(config["project"]["requires-python"])  # type: ignore[index]
    found = re.fullmatch(r">=\s*(\d+)\.(\d+)", spec.strip())
    assert found, f"requires-python {spec!r} is not of the form >=X.Y"
    return int(found.group(1)), int(found.group(2))


def test_ruff_and_mypy_check_the_oldest_python_declared() -> None:
    config = _config()
    major, minor = oldest_python(config)
    tool = config["tool"]
    assert tool["ruff"]["target-version"] == f"py{major}{minor}"  # type: ignore[index]
    assert tool["mypy"]["python_version"] == f"{major}.{minor}"  # type: ignore[index]


def test_mypy_ignores_missing_imports_only_for_named_libraries() -> None:
    """A global ignore_missing_imports hid `import tomllib` under Python 3.10."""
    mypy = _config()["tool"]["mypy"]  # type: ignore[index]
    assert "ignore_missing_imports" not in mypy
    overrides = mypy["overrides"]
    assert overrides
    imported = {name.split(".")[0] for f in PACKAGE.rglob("*.py") for name in imports_of(f)}
    for override in overrides:
        assert override["ignore_missing_imports"] is True
        for module in override["module"]:
            assert not module.startswith("vpcli"), module
            assert module.removesuffix(".*").split(".")[0] in imported, f"{module} is not used"


def newer_imports(oldest: tuple[int, int]) -> list[str]:
    """The imports of standard-library modules newer than ``oldest``, file by file."""
    return [
        f"{file.relative_to(PACKAGE)} imports {name} (Python {'.'.join(map(str, v))})"
        for file in sorted(PACKAGE.rglob("*.py"))
        for name in imports_of(file)
        if (v := NEWER_STDLIB.get(name)) is not None and v > oldest
    ]


def test_the_code_imports_no_module_newer_than_the_oldest_python() -> None:
    newer = newer_imports(oldest_python(_config()))
    assert not newer, "\n".join(newer)


def test_the_check_reports_tomllib_under_python_3_10() -> None:
    """The defect this guards against: `import tomllib` with requires-python >= 3.10."""
    newer = newer_imports((3, 10))
    assert "config.py imports tomllib (Python 3.11)" in newer
