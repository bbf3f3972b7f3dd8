"""API keys: `s3d_<prefix>_<secret>`, stored as SHA-256, compared in constant time."""

from __future__ import annotations

import hashlib
import hmac
import secrets
from dataclasses import dataclass

KEY_PREFIX = "s3d"
PREFIX_BYTES = 6
SECRET_BYTES = 32
SIGNATURE_HEX = 32


@dataclass(frozen=True)
class Principal:
    """Who is calling: the admin, or a key of one site with a scope."""

    admin: bool
    site_id: int | None = None
    scope: str = "read"
    key_id: int | None = None

    def can_read(self, site_id: int) -> bool:
        return self.admin or self.site_id == site_id

    def can_write(self, site_id: int) -> bool:
        return self.admin or (self.site_id == site_id and self.scope == "write")


def new_key() -> tuple[str, str, str]:
    """A fresh key: (full key shown once to the caller, lookup prefix, hash to store)."""
    prefix = secrets.token_hex(PREFIX_BYTES)
    key = f"{KEY_PREFIX}_{prefix}_{secrets.token_urlsafe(SECRET_BYTES)}"
    return key, prefix, hash_key(key)


def hash_key(key: str) -> str:
    return hashlib.sha256(key.encode()).hexdigest()


def key_prefix(key: str) -> str | None:
    """The lookup prefix of a well-formed key, else None."""
    parts = key.split("_", 2)
    if len(parts) != 3 or parts[0] != KEY_PREFIX or len(parts[1]) != 2 * PREFIX_BYTES:
        return None
    return parts[1]


def matches(key: str, stored_hash: str) -> bool:
    return hmac.compare_digest(hash_key(key).encode(), stored_hash.encode())


def sign(secret: str, subject: str, expires: int) -> str:
    """A link token for `subject` valid until `expires` (unix seconds): `<expires>.<hmac>`."""
    digest = hmac.new(secret.encode(), f"{subject}:{expires}".encode(), hashlib.sha256).hexdigest()
    return f"{expires}.{digest[:SIGNATURE_HEX]}"


def verify(secret: str, subject: str, token: str, now: float) -> bool:
    expires, _, _ = token.partition(".")
    if not (expires.isascii() and expires.isdigit()) or int(expires) < now:
        return False
    return hmac.compare_digest(sign(secret, subject, int(expires)).encode(), token.encode())
