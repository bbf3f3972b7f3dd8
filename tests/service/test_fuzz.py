"""schemathesis against openapi.yaml on a live `scar3d serve` (all operations, a bounded budget):
no 5xx and no answer that contradicts the schema (status codes, content types, bodies)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.service.conftest import ADMIN_KEY, Server

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES_PER_OPERATION = 15
CHECKS = "not_a_server_error,status_code_conformance,content_type_conformance,response_schema_conformance"
PHASES = "examples,coverage,fuzzing,stateful"  # stateful: sequences along the OpenAPI links

pytestmark = pytest.mark.slow


def test_schemathesis_finds_no_server_error_and_no_schema_violation(tmp_path: Path) -> None:
    server = Server(tmp_path, f"sqlite:///{tmp_path / 'db.sqlite'}", extra_env={"SCAR3D_WORKERS": "0"})
    server.start()
    cli = shutil.which("schemathesis") or str(Path(sys.executable).parent / "schemathesis")
    try:
        command = [cli, "run", str(ROOT / "openapi.yaml"), "--url", server.url,
                   "-H", f"Authorization: Bearer {ADMIN_KEY}", "--max-examples", str(EXAMPLES_PER_OPERATION),
                   "--checks", CHECKS, "--phases", PHASES, "--seed", "1"]  # fmt: skip
        run = subprocess.run(command, capture_output=True, text=True, timeout=600)
    finally:
        server.stop()
    assert run.returncode == 0, run.stdout[-6000:] + run.stderr[-2000:]
    assert " generated, " in run.stdout and "failures" not in run.stdout.lower(), run.stdout[-2000:]
    assert "Traceback" not in server.log
