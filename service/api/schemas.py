"""Request and response bodies (`XCreate` / `XPublic`)."""

from __future__ import annotations

from datetime import datetime
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

SITE_NAME = r"^[a-z0-9][a-z0-9_-]{0,62}$"


NO_NUL = r"^[^\x00]*$"
"""Free text: anything but NUL (PostgreSQL text cannot hold it; refused on every database alike)."""


class SiteCreate(BaseModel):
    name: str = Field(pattern=SITE_NAME, description="Lower-case letters, digits, '-' and '_'; used in URLs.")
    description: str = Field(default="", max_length=2000, pattern=NO_NUL)


class SitePublic(BaseModel):
    name: str
    description: str
    created_at: datetime
    latest_version: int | None
    versions: int
    retention: dict[str, int] | None = Field(
        default=None, description="The site's own retention policy; null: the server's (SCAR3D_RETENTION)."
    )
    links: dict[str, str]


class KeyCreate(BaseModel):
    site: str = Field(pattern=SITE_NAME)
    scope: Literal["read", "write"] = "read"
    name: str = Field(default="", max_length=200, pattern=NO_NUL)


class KeyPublic(BaseModel):
    id: int
    prefix: str
    site: str
    scope: str
    name: str
    created_at: datetime
    revoked: bool


class KeyCreated(KeyPublic):
    key: str = Field(description="The secret; shown once, store it now.")


class VersionPublic(BaseModel):
    site: str
    number: int
    parent: int | None
    state: str
    created_at: datetime
    gaussians: int
    cameras: int
    images: int
    job: str | None
    pinned: bool = Field(default=False, description="Kept by every retention policy until unpinned.")
    stored_bytes: int | None = Field(
        default=None, description="Bytes this version added to storage (chunks its parent did not have)."
    )
    links: dict[str, str]


class Retention(BaseModel):
    """A site's retention policy; a field left out takes the policy's default (service/gc.py)."""

    keep_last: int | None = Field(default=None, ge=0, description="The newest versions kept.")
    daily_days: int | None = Field(
        default=None, ge=0, description="Newest version of each day, this many days back."
    )
    weekly_weeks: int | None = Field(
        default=None, ge=0, description="Newest of each ISO week, this many weeks back."
    )
    monthly_months: int | None = Field(
        default=None, ge=0, description="Newest of each month, this many months back."
    )


class ChangePublic(BaseModel):
    """A change object found by a batch job, with the version that job committed."""

    version: int
    job: str
    id: int
    label: str
    box_min: list[float]
    box_max: list[float]
    views: list[str]


class JobPublic(BaseModel):
    id: str
    site: str
    kind: str
    state: Literal["queued", "running", "succeeded", "failed", "cancelled"]
    stage: str
    progress: float
    attempts: int
    error: str | None
    error_type: str | None
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    base_version: int | None
    result_version: int | None
    cancel_requested: bool
    webhook: str | None = Field(description="Delivery state of the webhook: sending, delivered or failed.")
    stage_seconds: dict[str, float]
    summary: dict[str, Any]
    links: dict[str, str]


class RefitRequest(BaseModel):
    """A full re-fit of the site's 3DGS from all its current photos."""

    model_config = ConfigDict(extra="forbid")

    iterations: int | None = Field(
        default=None, ge=1, le=100_000,
        description="Optimisation steps (default: the service's RefitConfig.train.iterations).",
    )  # fmt: skip
    webhook_url: str | None = Field(default=None, max_length=2000, description="POSTed the job when it ends.")


class Health(BaseModel):
    status: str
    checks: dict[str, str] = {}


class Problem(BaseModel):
    """RFC 9457 problem details (media type application/problem+json)."""

    type: str = Field(description="Stable identifier of the kind of error: urn:scar3d:problem:<name>.")
    title: str
    status: int
    detail: str = Field(description="What went wrong and what to do about it.")
    instance: str | None = None
    file: str | None = Field(default=None, description="The uploaded file or form field at fault.")
    errors: list[dict[str, Any]] | None = Field(
        default=None, description="Field errors of a validation-error."
    )


PROBLEM_REF = "#/components/schemas/Problem"
PROBLEM_STATUSES = {400: "Bad request", 401: "No or invalid API key", 403: "The key may not do this",
                    404: "Not found", 409: "Conflicts with the current state",
                    410: "Deleted by the retention rules", 413: "Too large",
                    415: "Unsupported media type", 422: "Invalid request", 500: "Internal error",
                    503: "Unavailable"}  # fmt: skip
PROBLEM_RESPONSES: dict[int | str, dict[str, Any]] = {
    status: {
        "description": text,
        "content": {"application/problem+json": {"schema": {"$ref": PROBLEM_REF}}},
    }
    for status, text in PROBLEM_STATUSES.items()
}
