"""Sites: create (admin), list and show (what the key may see)."""

from __future__ import annotations

import json
from typing import Annotated, Any

from fastapi import APIRouter, Query, Response
from sqlalchemy.exc import IntegrityError

from service.api.deps import AdminDep, PrincipalDep, ReadSite, SessionDep, StateDep
from service.api.errors import ApiError
from service.api.present import site_public
from service.api.schemas import ChangePublic, Retention, SiteCreate, SitePublic
from service.db import crud
from service.jobs.runner import CHANGE_FIELDS

router = APIRouter(prefix="/sites", tags=["sites"])


@router.post("", status_code=201, response_model=SitePublic)
def create_site(body: SiteCreate, db: SessionDep, _: AdminDep, response: Response) -> SitePublic:
    """Create a site (admin key)."""
    if crud.get_site(db, body.name) is not None:
        raise ApiError(409, "site-exists", f"a site named {body.name!r} exists already; pick another name")
    try:
        site = crud.create_site(db, body.name, body.description)
    except IntegrityError as exc:
        raise ApiError(409, "site-exists", f"a site named {body.name!r} exists already") from exc
    response.headers["Location"] = f"/v1/sites/{site.name}"
    return site_public(db, site)


@router.get("", response_model=list[SitePublic])
def list_sites(db: SessionDep, principal: PrincipalDep) -> list[SitePublic]:
    """Every site (admin) or the key's own site."""
    rows = crud.list_sites(db, None if principal.admin else principal.site_id)
    return [site_public(db, s) for s in rows]


@router.get("/{site}", response_model=SitePublic)
def get_site(site: ReadSite, db: SessionDep) -> SitePublic:
    return site_public(db, site)


@router.put("/{site}/retention", response_model=SitePublic)
def set_retention(site: ReadSite, body: Retention, db: SessionDep, _: AdminDep) -> SitePublic:
    """Give the site its own retention policy (admin key); `scar3d gc` and the service apply it."""
    site.retention = body.model_dump(exclude_none=True)
    db.flush()
    return site_public(db, site)


@router.delete("/{site}/retention", response_model=SitePublic)
def reset_retention(site: ReadSite, db: SessionDep, _: AdminDep) -> SitePublic:
    """The site follows the server's retention policy (SCAR3D_RETENTION) again."""
    site.retention = None
    db.flush()
    return site_public(db, site)


MAX_VERSION = 2**31 - 1
"""Largest version number (the database column is a 32-bit integer)."""


@router.get("/{site}/changes", response_model=list[ChangePublic])
def list_changes(
    site: ReadSite,
    db: SessionDep,
    state: StateDep,
    since: Annotated[
        int, Query(ge=0, le=MAX_VERSION, description="Only changes of versions after this one.")
    ] = 0,
) -> list[ChangePublic]:
    """Change objects found by the site's batch jobs, oldest first, with the version each committed."""
    out = []
    for job in crud.change_jobs(db, site.id, since):
        objects: list[dict[str, Any]] | None = (job.summary or {}).get("changes")
        if objects is None and job.result_location:  # a job from before the summaries listed them
            doc = json.loads(state.storage.read_bytes(f"{job.result_location}/result.json"))
            objects = doc.get("objects", [])
        for obj in objects or []:
            fields = {k: obj[k] for k in CHANGE_FIELDS}
            out.append(ChangePublic(version=job.result_version or 0, job=job.public_id, **fields))
    return out
