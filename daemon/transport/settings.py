"""``[zenoh.tls]`` and ``[zenoh.access_control]``: TLS links and who may join a bench's keys.

Off by default: a default bench listens on loopback only (``[zenoh]``), where the operating
system's users are the boundary. A bench whose processes run on several machines turns both on
(deploy/README.md, "Multi-host"): every link is TLS with mutual authentication against the
bench's CA, and the access control admits only the certificate common names listed, on the
run keys (``rths/**``, ``rths_replay/**``) and nothing else.
"""

from __future__ import annotations

from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

__all__ = ["AccessControlConfig", "TlsConfig"]


class _Section(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class TlsConfig(_Section):
    """TLS on every Zenoh link of this process (``transport/link/tls``).

    With ``enabled``, every endpoint must be ``tls/HOST:PORT`` and Zenoh accepts no other
    protocol (``transport/link/protocols = ["tls"]``). The files are PEM; ``rths certs
    generate`` writes an example set. Relative paths are taken from the working directory.
    Before a session opens, rths checks that the files exist, parse, belong together and are
    within their validity dates, and refuses to start otherwise.
    """

    enabled: bool = Field(False, description="TLS on every link (endpoints tls/HOST:PORT)")
    ca_certificate: Path | None = Field(
        None, description="PEM certificate of the bench's CA, which signed every peer's"
    )
    certificate: Path | None = Field(
        None, description="PEM certificate of this process (listen and connect side)"
    )
    private_key: Path | None = Field(
        None, description="PEM private key of `certificate` (unencrypted; keep it mode 0600)"
    )
    mutual: bool = Field(
        True, description="mutual TLS: a listener also checks the connecting side's certificate"
    )
    verify_name: bool = Field(
        True,
        description="check that a peer's certificate names the host it is reached at (SAN)",
    )
    close_link_on_expiration: bool = Field(
        True, description="close a link when the peer's certificate expires"
    )
    expiry_warning_days: float = Field(
        30.0,
        ge=0,
        le=3650.0,
        description="`rths doctor` warns this long before a certificate expires (d)",
    )

    @model_validator(mode="after")
    def _files_when_enabled(self) -> TlsConfig:
        if self.enabled:
            missing = [
                n
                for n in ("ca_certificate", "certificate", "private_key")
                if getattr(self, n) is None
            ]
            if missing:
                raise ValueError(f"TLS is enabled but {', '.join(missing)} not given")
        return self


class AccessControlConfig(_Section):
    """Zenoh access control (``access_control``): deny by default, admit listed certificates.

    The peers whose TLS certificate has one of ``common_names`` may publish, subscribe, query
    and declare liveliness on this bench's keys (``rths/**``, ``rths_replay/**``); anything
    else, and any other peer, is denied. Needs mutual TLS (``[zenoh.tls]``), which is how a
    peer's common name is known.
    """

    enabled: bool = Field(False, description="deny every peer but those listed")
    common_names: list[str] = Field(
        default_factory=list,
        description="certificate common names (CN) admitted, e.g. the names given to "
        "`rths certs generate --name`",
    )

    @field_validator("common_names")
    @classmethod
    def _names(cls, v: list[str]) -> list[str]:
        for n in v:
            if not n or n != n.strip():
                raise ValueError(f"common name {n!r} is empty or has surrounding blanks")
        return v

    @model_validator(mode="after")
    def _some_names(self) -> AccessControlConfig:
        if self.enabled and not self.common_names:
            raise ValueError("access control is enabled but common_names is empty")
        return self
