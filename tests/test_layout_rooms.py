"""The rooms of the house (ARCHITECTURE.md): ``hardware/`` is the drifter and the protocol it
speaks and imports no other project package; between the top folders imports run one way only,
flows -> tasks -> catalog -> hardware, with no circle. Read from the code's own import statements
(module level and inside functions alike), so a new upward import fails here."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ORDER = ("flows", "tasks", "catalog", "hardware")   # each may import only the rooms after it


def imports_of(path: Path) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import statement in ``path``, at any depth."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.append((node.lineno, node.module))
    return out


def modules(room: str) -> list[Path]:
    return sorted(p for p in (ROOT / room).rglob("*.py") if "__pycache__" not in p.parts)


def test_imports_of_sees_imports_inside_functions(tmp_path):
    """The walker itself: a constructed module with a nested and a relative import."""
    f = tmp_path / "m.py"
    f.write_text("import os\n\ndef g():\n    from tasks.grid import Grid\n    from . import sibling\n")
    assert imports_of(f) == [(1, "os"), (4, "tasks.grid")]


def test_hardware_imports_no_other_project_package():
    """The drifter installs ``hardware/`` alone (the ``onboard`` extra): gateway included."""
    found = [f"{p.relative_to(ROOT)}:{line}: {mod}" for p in modules("hardware") for line, mod in imports_of(p)
             if mod.split(".")[0] in {"tasks", "flows", "catalog"}]
    assert modules("hardware") and found == []


@pytest.mark.parametrize("room", ORDER)
def test_imports_between_top_folders_run_one_way(room):
    below = set(ORDER[ORDER.index(room) + 1:])
    above = set(ORDER) - below - {room}
    found = [f"{p.relative_to(ROOT)}:{line}: {mod}" for p in modules(room) for line, mod in imports_of(p)
             if mod.split(".")[0] in above]
    assert found == []
