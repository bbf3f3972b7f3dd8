"""Sites: create (admin), list and show (what the key may see)."""

from __future__ import annotations

from fastapi import APIRouter, Response
from sqlalchemy.exc import IntegrityError

from service.api.deps import AdminDep, PrincipalDep, ReadSite, SessionDep
from service.api.errors import ApiError
from service.api.present import site_public
from service.api.schemas import SiteCreate, SitePublic
from service.db import crud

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
