"""docker/: the compose file and images have the shape docs/operations.md promises. (No container
engine runs on the CI machine, so `docker compose config` is not run here; see the README.)"""

from __future__ import annotations

import re
from pathlib import Path

import yaml

DOCKER = Path(__file__).resolve().parents[1] / "docker"
SCAR3D_SERVICES = ("migrate", "api", "worker")


def _compose() -> dict:  # type: ignore[type-arg]
    return yaml.safe_load((DOCKER / "compose.yaml").read_text())  # type: ignore[no-any-return]


def test_compose_has_every_service_configured_by_environment_only() -> None:
    compose = _compose()
    services = compose["services"]
    assert {"api", "worker", "migrate", "postgres", "redis", "minio"} <= set(services)
    for name in SCAR3D_SERVICES:
        env = services[name]["environment"]
        assert env["SCAR3D_EXECUTOR"] == "celery" and env["SCAR3D_DATABASE_URL"].startswith(
            "postgresql+psycopg://"
        )
        assert env["SCAR3D_BROKER_URL"].startswith("redis://redis") and env["SCAR3D_STORAGE_URL"].startswith(
            "s3://"
        )
        assert "volumes" not in services[name], f"{name} must keep no state on the host"
        assert not any("env_file" in k for k in services[name])
    assert services["migrate"]["command"] == ["scar3d", "db", "upgrade"]
    for name in ("api", "worker"):
        assert services[name]["depends_on"]["migrate"] == {"condition": "service_completed_successfully"}
        assert "healthcheck" in services[name]
    assert "/v1/readyz" in " ".join(services["api"]["healthcheck"]["test"])
    # Every ${VAR} the file reads has a default or a required-variable message.
    text = (DOCKER / "compose.yaml").read_text()
    for var in re.findall(r"(?<!\$)\$\{([^}]+)\}", text):
        assert ":-" in var or ":?" in var, var


def test_images_run_as_a_non_root_user_with_a_health_check() -> None:
    for name in ("Dockerfile", "Dockerfile.cuda"):
        text = (DOCKER / name).read_text()
        users = re.findall(r"^USER (\S+)", text, re.M)
        assert users and users[-1] not in ("root", "0"), name
        assert "HEALTHCHECK" in text and "/v1/healthz" in text, name
        assert "torch==2.13.0" in text and "COPY migrations" in text, name
    assert (
        "cu1" in (DOCKER / "Dockerfile.cuda").read_text()
        and "[postgres,s3,cuda]" in (DOCKER / "Dockerfile.cuda").read_text()
    )
