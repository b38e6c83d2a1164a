"""The ``[opcua]`` section of ``run.toml``: the supervisory server inside ``cabletrack run``.

Example (every key has this default except ``enabled``, false by default)::

    [opcua]
    enabled = true
    host = "127.0.0.1"                 # the address the server listens on
    port = 4840
    security = "none"                  # none: NoSecurity, the password travels in clear (warned)
                                       # basic256sha256: Sign & Encrypt with certificates
    users = "users.toml"               # `cabletrack users add` writes it (scrypt hashes)
    allow_anonymous = false            # true: anonymous sessions may read (never command)
    certificate = "pki/server-cert.der"  # `cabletrack opcua cert --out pki` writes these three
    private_key = "pki/server-key.pem"
    trusted_clients = "pki/trusted"    # the client certificates (DER or PEM) that may connect
    application_uri = "urn:cabletrack:server"
    events_kept = 20                   # the latest events shown in Tracker.Events.Latest

Relative paths are relative to the folder of the run file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

__all__ = ["OpcuaConfig", "SECURITY_MODES"]

SECURITY_MODES = ("none", "basic256sha256")


class OpcuaConfig(BaseModel):
    """The OPC UA server's settings (module docstring)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    enabled: bool = Field(False, description="Start the OPC UA server with the service.")
    host: str = Field("127.0.0.1", description="Listening address.")
    port: int = Field(4840, ge=1, le=65535, description="Listening TCP port.")
    security: Literal["none", "basic256sha256"] = Field(
        "none", description="none: NoSecurity (password in clear); basic256sha256: Sign & Encrypt.")
    users: str | None = Field(None, description="The users file (cabletrack users add).")
    allow_anonymous: bool = Field(False, description="Anonymous sessions may read (never command).")
    certificate: str = Field("pki/server-cert.der", description="The server's certificate (DER or PEM).")
    private_key: str = Field("pki/server-key.pem", description="The server's private key (PEM).")
    trusted_clients: str = Field("pki/trusted", description="Folder of the trusted client certificates.")
    application_uri: str = Field("urn:cabletrack:server", description="The server's application URI (in its certificate).")
    events_kept: int = Field(20, ge=1, le=1000, description="Latest events in Tracker.Events.Latest.")

    @model_validator(mode="after")
    def _who(self) -> "OpcuaConfig":
        if self.enabled and self.users is None and not self.allow_anonymous:
            raise ValueError("opcua.enabled needs opcua.users (a users file from `cabletrack users add`), "
                             "or allow_anonymous = true for a read-only server")
        return self

    @property
    def endpoint(self) -> str:
        """The endpoint URL clients connect to."""
        return f"opc.tcp://{self.host}:{self.port}/cabletrack/"

    def relative_to(self, base) -> "OpcuaConfig":
        """A copy with its relative paths made relative to the folder ``base``."""
        def p(v):
            return v if v is None or Path(v).is_absolute() else str(Path(base) / v)

        return self.model_copy(update={k: p(getattr(self, k)) for k in
                                       ("users", "certificate", "private_key", "trusted_clients")})
