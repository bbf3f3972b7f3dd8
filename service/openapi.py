"""The app's OpenAPI document as YAML (`scar3d openapi` writes openapi.yaml)."""

from __future__ import annotations

import yaml

from service.config import Settings


def openapi_yaml() -> str:
    from service.api.app import create_app

    app = create_app(Settings(database_url="sqlite://", storage_url="memory://openapi"), run_jobs=False)
    return yaml.safe_dump(app.openapi(), sort_keys=False, allow_unicode=True)
