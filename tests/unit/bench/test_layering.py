"""The CLI uses the benchmarks, never the reverse: ``bench`` and ``stack`` do not import ``contextnav``."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]


def imported_modules(path: Path) -> set[str]:
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
    return out


@pytest.mark.parametrize("package", ["bench", "stack"])
def test_lower_packages_do_not_import_the_cli(package: str) -> None:
    files = sorted((ROOT / package).rglob("*.py"))
    assert files, f"no modules under {package}/"
    offenders = {str(f.relative_to(ROOT)): sorted(m for m in imported_modules(f) if m.split(".")[0] == "contextnav")
                 for f in files}
    assert {f: m for f, m in offenders.items() if m} == {}


def test_the_check_sees_function_level_imports(tmp_path: Path) -> None:
    mod = tmp_path / "m.py"
    mod.write_text("def f():\n    from contextnav.cli import main\n    import contextnav.recording\n")
    assert imported_modules(mod) == {"contextnav.cli", "contextnav.recording"}
