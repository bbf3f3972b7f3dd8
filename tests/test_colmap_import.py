import subprocess
import sys
from pathlib import Path

import scar3d_core

SCRIPT = """
from scar3d_core.colmap_import import pycolmap
import cv2
import numpy as np
ok, buf = cv2.imencode(".png", np.arange(192, dtype=np.uint8).reshape(8, 8, 3))
assert ok and cv2.imdecode(buf, cv2.IMREAD_UNCHANGED).sum() == np.arange(192).sum()
print("png ok", pycolmap.__name__)
"""


def test_pycolmap_then_cv2_png_does_not_abort() -> None:
    # In a child process: the failure mode is an abort of the whole interpreter.
    done = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "png ok pycolmap" in done.stdout


def test_pycolmap_is_imported_in_one_place_only() -> None:
    root = Path(scar3d_core.__file__).parent
    offenders = [
        str(path.relative_to(root))
        for path in root.rglob("*.py")
        if path.name != "colmap_import.py"
        and any(
            line.strip().startswith(("import pycolmap", "from pycolmap"))
            for line in path.read_text().splitlines()
        )
    ]
    assert offenders == []
