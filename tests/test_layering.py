"""scar3d_core never imports service (DESIGN.md, Layers), and sfm does not reach into detect."""

import ast
from pathlib import Path

CORE = Path(__file__).resolve().parents[1] / "scar3d_core"


def _imports(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def test_core_does_not_import_the_service() -> None:
    offenders = [str(p) for p in CORE.rglob("*.py") if any(n.split(".")[0] == "service" for n in _imports(p))]
    assert not offenders, offenders


def test_registration_does_not_depend_on_detection() -> None:
    offenders = [
        str(p)
        for p in (CORE / "sfm").rglob("*.py")
        if any(n.startswith("scar3d_core.detect") for n in _imports(p))
    ]
    assert not offenders, offenders
