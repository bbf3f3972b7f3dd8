"""Site API keys (admin key only)."""

from __future__ import annotations

from fastapi import APIRouter, Response

from service.api.deps import AdminDep, SessionDep
from service.api.errors import ApiError
from service.api.present import key_public
from service.api.schemas import KeyCreate, KeyCreated, KeyPublic
from service.db import crud

router = APIRouter(prefix="/keys", tags=["keys"])


@router.post("", status_code=201, response_model=KeyCreated)
def create_key(body: KeyCreate, db: SessionDep, _: AdminDep) -> KeyCreated:
    """A key for one site, 'read' or 'write' scope; the secret is in this answer only."""
    site = crud.get_site(db, body.site)
    if site is None:
        raise ApiError(404, "site-not-found", f"no site named {body.site!r}; create it with POST /v1/sites")
    row, secret = crud.create_key(db, site.id, body.scope, body.name)
    return KeyCreated(**key_public(db, row).model_dump(), key=secret)


@router.get("", response_model=list[KeyPublic])
def list_keys(db: SessionDep, _: AdminDep) -> list[KeyPublic]:
    return [key_public(db, k) for k in crud.list_keys(db)]


@router.delete("/{key_id}", status_code=204)
def revoke_key(key_id: int, db: SessionDep, _: AdminDep) -> Response:
    if crud.revoke_key(db, key_id) is None:
        raise ApiError(404, "key-not-found", f"no key with id {key_id}")
    return Response(status_code=204)
