"""MAVLink 2 signing keys for the bridge, from a file or an environment variable.

A key on the command line would land in shell history and ``ps``; a file or an
environment variable does not. The key object never prints its bytes, so it cannot
leak into a log line, an event, a recording or summary.json by accident.
"""

from __future__ import annotations

import os
from pathlib import Path

from acr_flight.config import ConfigError

#: Environment variable read when no key file is given.
KEY_ENV = "ACR_SIGNING_KEY"


class SigningKey:
    """32 secret bytes; ``repr``/``str`` show only a short fingerprint-free placeholder."""

    __slots__ = ("_secret",)

    def __init__(self, secret: bytes):
        if len(secret) != 32:
            raise ConfigError(f"a MAVLink signing key is 32 bytes (64 hex characters), got {len(secret)} bytes")
        self._secret = bytes(secret)

    @property
    def secret(self) -> bytes:
        return self._secret

    def hex(self) -> str:
        """For handing to a simulator subprocess only; never log the result."""
        return self._secret.hex()

    def __repr__(self) -> str:
        return "SigningKey(<redacted>)"

    __str__ = __repr__


def parse_key(text: str, source: str) -> SigningKey:
    """64 hex characters (surrounding whitespace ignored); errors name the source, never the text."""
    try:
        secret = bytes.fromhex(text.strip())
    except ValueError:
        raise ConfigError(f"{source}: signing key is not 64 hex characters") from None
    try:
        return SigningKey(secret)
    except ConfigError as e:
        raise ConfigError(f"{source}: {e}") from None


def load_signing_key(path: str | Path | None = None, env: str = KEY_ENV) -> SigningKey | None:
    """The key from ``path`` if given, else from ``$env`` if set, else None (signing off)."""
    if path is not None:
        try:
            return parse_key(Path(path).read_text(), str(path))
        except OSError as e:
            raise ConfigError(f"{path}: cannot read the signing key file ({e.strerror})") from None
    text = os.environ.get(env)
    if text:
        return parse_key(text, f"${env}")
    return None
