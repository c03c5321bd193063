"""Signed model announcements: Ed25519 (the ``cryptography`` package) over the announcement's canonical JSON.

Why Ed25519 and not an HMAC with a shared secret: the trainer signs with a private key that only it
holds, and servers verify with the public key. A server is the part most exposed to the network (it
answers HTTP); with an HMAC, whoever took over one server could sign models for all of them. With a
public key, a server holds nothing that lets it sign.

Keys travel as base64 of their 32 raw bytes, so they fit an environment variable or an env file:
``FSNET_MODEL_SIGNING_KEY`` (private, the trainer) and ``FSNET_MODEL_VERIFY_KEY`` (public, servers).
``fsnet keygen`` prints a fresh pair; ``fsnet up`` makes one per run for its children.

What a signature covers (shared/messages/model.py, ``signed_bytes``): every announcement field,
including the SHA-256 of the weights and of ``model.json`` and ``created_ns``, so the bytes a server
fetches are authenticated through the digests, whoever answers the weights query.
"""

from __future__ import annotations

import base64
import binascii
from dataclasses import dataclass

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey
from cryptography.hazmat.primitives.serialization import Encoding, NoEncryption, PrivateFormat, PublicFormat

from fsnet.shared.messages.model import ModelAnnouncement, signed_bytes

_KEY_BYTES = 32


class AnnouncementRefused(ValueError):
    """An announcement a server will not act on; ``reason`` is the metric label."""

    def __init__(self, reason: str, detail: str):
        super().__init__(detail)
        self.reason = reason


def _raw_key(text: str, what: str) -> bytes:
    try:
        raw = base64.b64decode(text.strip(), validate=True)
    except (binascii.Error, ValueError):
        raw = b""
    if len(raw) != _KEY_BYTES:
        raise ValueError(f"{what} must be base64 of {_KEY_BYTES} bytes (make a pair with `fsnet keygen`)")
    return raw


def _b64(raw: bytes) -> str:
    return base64.b64encode(raw).decode()


@dataclass(frozen=True)
class SigningKey:
    """The trainer's private key."""

    key: Ed25519PrivateKey

    @classmethod
    def from_base64(cls, text: str) -> SigningKey:
        return cls(Ed25519PrivateKey.from_private_bytes(_raw_key(text, "the model signing key")))

    def to_base64(self) -> str:
        return _b64(self.key.private_bytes(Encoding.Raw, PrivateFormat.Raw, NoEncryption()))

    def verify_key(self) -> VerifyKey:
        return VerifyKey(self.key.public_key())


@dataclass(frozen=True)
class VerifyKey:
    """A server's public key."""

    key: Ed25519PublicKey

    @classmethod
    def from_base64(cls, text: str) -> VerifyKey:
        return cls(Ed25519PublicKey.from_public_bytes(_raw_key(text, "the model verify key")))

    def to_base64(self) -> str:
        return _b64(self.key.public_bytes(Encoding.Raw, PublicFormat.Raw))


def generate_keypair() -> tuple[SigningKey, VerifyKey]:
    signing = SigningKey(Ed25519PrivateKey.generate())
    return signing, signing.verify_key()


def sign_announcement(message: ModelAnnouncement, key: SigningKey) -> ModelAnnouncement:
    """``message`` with ``signature`` set."""
    signature = key.key.sign(signed_bytes(message))
    return message.model_copy(update={"signature": _b64(signature)})


def verify_announcement(message: ModelAnnouncement, key: VerifyKey | None, allow_unsigned: bool = False) -> None:
    """Raise :class:`AnnouncementRefused` unless ``message`` is signed by ``key``.

    ``allow_unsigned`` (development only) accepts an announcement without a signature; a signature
    that is present is always checked, and refused when it is wrong.
    """
    if message.signature is None:
        if allow_unsigned:
            return
        raise AnnouncementRefused("unsigned", f"announcement {message.version!r} is not signed")
    if key is None:
        if allow_unsigned:
            return
        raise AnnouncementRefused("no_key", f"announcement {message.version!r} is signed, but this server "
                                  "has no FSNET_MODEL_VERIFY_KEY to check it with")
    try:
        signature = base64.b64decode(message.signature, validate=True)
        key.key.verify(signature, signed_bytes(message))
    except (binascii.Error, ValueError, InvalidSignature):
        raise AnnouncementRefused("bad_signature", f"announcement {message.version!r} has a signature "
                                  "that does not verify with FSNET_MODEL_VERIFY_KEY") from None
