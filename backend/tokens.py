"""API tokens: made once, shown once, kept only as their SHA-256."""

from __future__ import annotations

import hashlib
import secrets

from sqlalchemy.orm import Session as DB

from backend import repository as repo
from backend.models import ApiToken

PREFIX = "fst_"


def digest(token: str) -> str:
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def create(db: DB, name: str) -> str:
    """A new token named ``name``; the caller shows it once: only its hash is stored."""
    name = name.strip()
    if not name:
        raise ValueError("a token needs a name (who or what uses it)")
    token = PREFIX + secrets.token_urlsafe(32)
    repo.add(db, ApiToken(name=name, token_sha256=digest(token)))
    return token


def verify(db: DB, token: str) -> ApiToken | None:
    """The token's record, or None if it was never issued or was revoked."""
    return repo.token_by_hash(db, digest(token.strip()))


def revoke(db: DB, name: str) -> int:
    """Delete every token named ``name``; how many there were."""
    return repo.delete_tokens_named(db, name)
