"""Who can reach a server: a server beyond loopback never starts without a token unless told
so, and serves TLS from a certificate and key that are checked before anything starts."""

from __future__ import annotations

import ipaddress
import secrets
import ssl
from dataclasses import dataclass
from pathlib import Path

from stribeck.core.errors import StribeckError

LOOPBACK_NAMES = frozenset({"localhost"})
TOKEN_BYTES = 24
"""a made token's randomness [bytes] (32 URL-safe characters)"""


def is_loopback(host: str) -> bool:
    """Whether ``host`` (a bind address or a URL's host) reaches this machine only."""
    if host.lower() in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True)
class Door:
    """The token a server serves with, and whether it was made at start (then it is printed)."""

    token: str | None
    made: bool = False


def door_for(host: str, token: str | None, allow_no_token: bool) -> Door:
    """The token for a server on ``host``: the one given; on loopback or when told so, none;
    otherwise a random one, as Jupyter does."""
    if token:
        return Door(token)
    if is_loopback(host) or allow_no_token:
        return Door(None)
    return Door(secrets.token_urlsafe(TOKEN_BYTES), made=True)


@dataclass(frozen=True)
class Tls:
    """A certificate chain and its private key, both PEM files."""

    certfile: Path
    keyfile: Path

    @classmethod
    def from_args(cls, certfile: str | None, keyfile: str | None) -> Tls | None:
        """None without either; StribeckError with only one, or with files that don't pair."""
        if certfile is None and keyfile is None:
            return None
        if certfile is None or keyfile is None:
            raise StribeckError("TLS needs both --ssl-certfile and --ssl-keyfile")
        tls = cls(Path(certfile), Path(keyfile))
        tls.server_context()  # fails here, naming why, before the loop starts
        return tls

    def server_context(self) -> ssl.SSLContext:
        """A server's TLS context; StribeckError naming the file and the reason."""
        context = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
        for path in (self.certfile, self.keyfile):
            if not path.is_file():
                raise StribeckError(f"TLS: no file {path}")
        try:
            context.load_cert_chain(self.certfile, self.keyfile)
        except ssl.SSLError as exc:
            why = "the key is not the certificate's" if "KEY_VALUES_MISMATCH" in str(exc) else exc.reason or str(exc)
            raise StribeckError(f"TLS: {self.certfile} and {self.keyfile}: {why}") from None
        return context

    def pem(self) -> tuple[bytes, bytes]:
        """The certificate chain and the key, as the Foxglove server takes them."""
        return self.certfile.read_bytes(), self.keyfile.read_bytes()
