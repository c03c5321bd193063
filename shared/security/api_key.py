"""The one API-key check, shared by HTTP (the ``Authorization`` header) and the ``fsnet/estimate``
queryable (the query's attachment): both carry ``Bearer <key>``."""

from __future__ import annotations

import secrets

from pydantic import SecretStr

_SCHEME = b"bearer"


def bearer_token(authorization: str | bytes | None) -> bytes | None:
    """The token of ``Bearer <token>`` (scheme case-insensitive, as in RFC 6750), else None."""
    if authorization is None:
        return None
    raw = authorization.encode() if isinstance(authorization, str) else bytes(authorization)
    scheme, _, token = raw.strip().partition(b" ")
    return token.strip() if scheme.lower() == _SCHEME and token.strip() else None


def api_key_matches(expected: SecretStr | None, token: bytes | None) -> bool:
    """True when no key is configured, or ``token`` is the key (a constant-time comparison)."""
    if expected is None:
        return True
    return token is not None and secrets.compare_digest(token, expected.get_secret_value().encode())
