"""MAVLink 2 signing: keys from a file or an environment variable, and the signing state of an
encoder or a parser, for the bridge and the simulator alike.

A key on the command line would land in shell history and ``ps``; a file or an environment
variable does not. The key object never prints its bytes, so it cannot leak into a log line, an
event, a recording or summary.json by accident.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from acr_flight.config import ConfigError

#: Environment variable read when no key file is given.
KEY_ENV = "ACR_SIGNING_KEY"
#: MAVLink signing timestamps count 10 us units since 2015-01-01 00:00 UTC.
_SIGNING_EPOCH_S = 1420070400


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
        """For handing to a simulator subprocess (in its environment) only; never log the result."""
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


def timestamp_now() -> int:
    """A signing timestamp for now: a new stream's must exceed every one its receivers have seen."""
    return int((time.time() - _SIGNING_EPOCH_S) * 100_000)


def sign_outgoing(signing, secret: bytes | None, link_id: int = 0, timestamp: int | None = None) -> None:
    """Make a pymavlink ``MAVLinkSigning`` sign what its encoder sends with ``secret`` (None: leave
    it unsigned) on ``link_id``, each (system, component, link) stream with its own timestamps."""
    if secret is None:
        return
    signing.secret_key, signing.sign_outgoing, signing.link_id = secret, True, link_id
    signing.timestamp = timestamp_now() if timestamp is None else timestamp


def verify_incoming(signing, secret: bytes | None) -> None:
    """Make a pymavlink ``MAVLinkSigning`` drop unsigned frames, wrong signatures and replays (the
    parser reports them as BAD_DATA "Invalid signature")."""
    if secret is not None:
        signing.secret_key, signing.timestamp = secret, timestamp_now()
