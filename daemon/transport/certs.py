"""Example TLS certificates for a bench, and the checks run on them before a session opens.

:func:`generate_certificates` writes a small private CA and one certificate per name (each
usable by Zenoh as listener and as connecting side: ``serverAuth`` and ``clientAuth``), as
``rths certs generate`` does. :func:`check_tls_files` refuses, with one clear line per problem,
a file that is missing, does not parse, is expired or not yet valid, a key that does not belong
to its certificate, a certificate that the CA did not sign, or a listen address the certificate
does not name. Both need the ``cryptography`` package (``pip install rths[tls]``): Zenoh itself
reads the files, but gives no usable message for an expired or mismatched one.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from daemon.errors import ConfigError, FieldError, InputError
from daemon.transport.security import endpoint_host

__all__ = [
    "CertificateInfo",
    "GeneratedCertificates",
    "check_tls_files",
    "generate_certificates",
    "read_certificate",
    "require_cryptography",
]

_EXTRA_HINT = "install the TLS extra: pip install 'rths[tls]' (the cryptography package)"
_REGEN_HINT = "make new ones with: rths certs generate --out DIR"


def require_cryptography() -> Any:
    """The ``cryptography.x509`` module, or an :class:`InputError` saying how to install it."""
    try:
        from cryptography import x509
    except ImportError:
        raise InputError(f"TLS certificates need the cryptography package: {_EXTRA_HINT}") from None
    return x509


def _utc(t: dt.datetime) -> str:
    return t.astimezone(dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")


@dataclass(frozen=True)
class CertificateInfo:
    """What ``rths doctor`` and the checks need to know about one certificate."""

    path: Path
    subject_cn: str
    issuer_cn: str
    not_before: dt.datetime
    not_after: dt.datetime
    serial: int
    sans: tuple[str, ...]
    is_ca: bool

    def days_left(self, now: dt.datetime | None = None) -> float:
        """Days until it expires (negative: expired that long ago)."""
        now = now or dt.datetime.now(dt.timezone.utc)
        return (self.not_after - now).total_seconds() / 86400.0

    def as_dict(self) -> dict[str, Any]:
        return {
            "path": str(self.path),
            "subject_cn": self.subject_cn,
            "issuer_cn": self.issuer_cn,
            "not_before": self.not_before.isoformat(),
            "not_after": self.not_after.isoformat(),
            "serial": f"{self.serial:x}",
            "sans": list(self.sans),
            "is_ca": self.is_ca,
        }


def _cn(name: Any) -> str:
    from cryptography.x509.oid import NameOID

    attrs = name.get_attributes_for_oid(NameOID.COMMON_NAME)
    return str(attrs[0].value) if attrs else ""


def _load_cert(path: Path) -> Any:
    x509 = require_cryptography()
    return x509.load_pem_x509_certificate(path.read_bytes())


def _info(path: Path, cert: Any) -> CertificateInfo:
    x509 = require_cryptography()
    try:
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        sans = tuple(
            [str(v) for v in san.get_values_for_type(x509.DNSName)]
            + [str(v) for v in san.get_values_for_type(x509.IPAddress)]
        )
    except x509.ExtensionNotFound:
        sans = ()
    try:
        is_ca = bool(cert.extensions.get_extension_for_class(x509.BasicConstraints).value.ca)
    except x509.ExtensionNotFound:
        is_ca = False
    return CertificateInfo(
        path=path,
        subject_cn=_cn(cert.subject),
        issuer_cn=_cn(cert.issuer),
        not_before=cert.not_valid_before_utc,
        not_after=cert.not_valid_after_utc,
        serial=int(cert.serial_number),
        sans=sans,
        is_ca=is_ca,
    )


def read_certificate(path: str | Path) -> CertificateInfo:
    """Parse a PEM certificate; :class:`InputError` if it is missing or not a certificate."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: no such certificate file")
    try:
        return _info(p, _load_cert(p))
    except ValueError as exc:
        raise InputError(f"{p}: not a PEM certificate ({exc})") from None


# -- generation ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class GeneratedCertificates:
    """Paths written by :func:`generate_certificates`."""

    folder: Path
    ca_certificate: Path
    ca_key: Path | None
    certificates: dict[str, tuple[Path, Path]]
    """name → (certificate, private key)."""
    not_after: dt.datetime

    def as_dict(self) -> dict[str, Any]:
        return {
            "folder": str(self.folder),
            "ca_certificate": str(self.ca_certificate),
            "ca_key": None if self.ca_key is None else str(self.ca_key),
            "certificates": {
                n: {"certificate": str(c), "private_key": str(k)}
                for n, (c, k) in self.certificates.items()
            },
            "not_after": self.not_after.isoformat(),
        }


def _san_entries(hosts: Iterable[str]) -> list[Any]:
    x509 = require_cryptography()
    out: list[Any] = []
    for h in hosts:
        try:
            out.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            out.append(x509.DNSName(h))
    return out


def _write_private(path: Path, data: bytes) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)


def _valid_name(name: str) -> str:
    if not name or any(c in name for c in "/\\\0") or name.startswith(".") or name != name.strip():
        raise InputError(f"--name {name!r}: a certificate name is a plain file name (no /, no .)")
    if name == "ca":
        raise InputError("--name ca: 'ca' is the CA's own file name; choose another")
    return name


def generate_certificates(
    out: str | Path,
    names: Sequence[str],
    hosts: Sequence[str] = ("localhost", "127.0.0.1", "::1"),
    days: float = 365.0,
    *,
    ca_certificate: Path | None = None,
    ca_key: Path | None = None,
    now: dt.datetime | None = None,
    overwrite: bool = False,
) -> GeneratedCertificates:
    """Write a CA (or use a given one) and a certificate + key per name into ``out``.

    Parameters
    ----------
    out
        Folder to write into (created); files ``ca.pem``, ``ca.key``, ``<name>.pem``,
        ``<name>.key`` (keys mode 0600).
    names
        Common names (CN) of the certificates, e.g. the processes ``supervisor``,
        ``numerical``, ``controller``, ``rig``, ``router``; the access control admits peers by
        these.
    hosts
        Host names and IP addresses every certificate is valid for (subjectAltName): the
        addresses the processes listen on, which a peer checks when it connects.
    days
        Validity from ``now`` (d).
    ca_certificate, ca_key
        An existing CA to sign with (e.g. to add a machine); a new one is made if None.
    now
        Start of validity (UTC); the current time if None (tests set it in the past to make
        an expired set).
    overwrite
        Replace existing files; otherwise an existing file is an :class:`InputError`.
    """
    require_cryptography()
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    if days <= 0:
        raise InputError(f"--days {days:g}: validity must be positive")
    names = [_valid_name(n) for n in names]
    if not names:
        raise InputError("give at least one --name")
    if len(set(names)) != len(names):
        raise InputError(f"--name given twice: {sorted(n for n in names if names.count(n) > 1)}")
    if not hosts:
        raise InputError("give at least one --host (an address the processes listen on)")
    if (ca_certificate is None) != (ca_key is None):
        raise InputError("--ca-cert and --ca-key go together")
    folder = Path(out)
    if folder.exists() and not folder.is_dir():
        raise InputError(f"--out {folder}: not a folder")
    targets = [folder / f"{n}.{ext}" for n in names for ext in ("pem", "key")]
    if ca_certificate is None:
        targets += [folder / "ca.pem", folder / "ca.key"]
    clash = [str(p) for p in targets if p.exists()]
    if clash and not overwrite:
        raise InputError(f"--out {folder}: would overwrite {', '.join(clash)} (use --overwrite)")
    start = (now or dt.datetime.now(dt.timezone.utc)) - dt.timedelta(minutes=1)
    end = start + dt.timedelta(days=days)
    pem = serialization.Encoding.PEM
    pkcs8 = serialization.PrivateFormat.PKCS8
    plain = serialization.NoEncryption()

    if ca_certificate is not None and ca_key is not None:
        ca_cert = _load_cert(Path(ca_certificate))
        ca_priv = serialization.load_pem_private_key(Path(ca_key).read_bytes(), password=None)
        if ca_priv.public_key().public_numbers() != ca_cert.public_key().public_numbers():
            raise InputError(f"--ca-key {ca_key} is not the key of --ca-cert {ca_certificate}")
        ca_path, ca_key_path = Path(ca_certificate), None
        end = min(end, ca_cert.not_valid_after_utc)
    else:
        ca_priv = ec.generate_private_key(ec.SECP256R1())
        ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "rths bench CA")])
        ca_cert = (
            x509.CertificateBuilder()
            .subject_name(ca_name)
            .issuer_name(ca_name)
            .public_key(ca_priv.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(start)
            .not_valid_after(end)
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(
                x509.KeyUsage(
                    digital_signature=True,
                    content_commitment=False,
                    key_encipherment=False,
                    data_encipherment=False,
                    key_agreement=False,
                    key_cert_sign=True,
                    crl_sign=True,
                    encipher_only=False,
                    decipher_only=False,
                ),
                critical=True,
            )
            .add_extension(
                x509.SubjectKeyIdentifier.from_public_key(ca_priv.public_key()), critical=False
            )
            .sign(ca_priv, hashes.SHA256())
        )
        folder.mkdir(parents=True, exist_ok=True)
        ca_path, ca_key_path = folder / "ca.pem", folder / "ca.key"
        _write_private(ca_key_path, ca_priv.private_bytes(pem, pkcs8, plain))
        ca_path.write_bytes(ca_cert.public_bytes(pem))
    folder.mkdir(parents=True, exist_ok=True)
    san = x509.SubjectAlternativeName(_san_entries(hosts))
    written: dict[str, tuple[Path, Path]] = {}
    for name in names:
        key = ec.generate_private_key(ec.SECP256R1())
        cert = (
            x509.CertificateBuilder()
            .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)]))
            .issuer_name(ca_cert.subject)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(start)
            .not_valid_after(end)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(san, critical=False)
            .add_extension(
                x509.ExtendedKeyUsage(
                    [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
                ),
                critical=False,
            )
            .add_extension(
                x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_cert.public_key()),
                critical=False,
            )
            .sign(ca_priv, hashes.SHA256())
        )
        c_path, k_path = folder / f"{name}.pem", folder / f"{name}.key"
        _write_private(k_path, key.private_bytes(pem, pkcs8, plain))
        c_path.write_bytes(cert.public_bytes(pem))
        written[name] = (c_path, k_path)
    return GeneratedCertificates(folder, ca_path, ca_key_path, written, end)


# -- checks -------------------------------------------------------------------------------------


def _wildcard(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_unspecified
    except ValueError:
        return False


def _covers(sans: Sequence[str], host: str) -> bool:
    try:
        ip = ipaddress.ip_address(host)
    except ValueError:
        return host.lower() in {s.lower() for s in sans}
    for s in sans:
        try:
            if ipaddress.ip_address(s) == ip:
                return True
        except ValueError:
            continue
    return False


def check_tls_files(
    tls: Any,
    listen: Sequence[str] = (),
    where: str = "zenoh.tls",
    now: dt.datetime | None = None,
) -> list[CertificateInfo]:
    """Check the files of a :class:`~daemon.transport.settings.TlsConfig`; raise on a problem.

    Parameters
    ----------
    tls
        The TLS settings (``enabled`` true).
    listen
        This process's listen endpoints: each host must be in the certificate's
        subjectAltName when ``verify_name`` is on (a connecting peer checks it).
    where
        Config location for messages.
    now
        The time to check validity at (UTC); now if None.

    Returns
    -------
    list[CertificateInfo]
        The CA certificate and this process's certificate.

    Raises
    ------
    ConfigError
        One :class:`~daemon.errors.FieldError` per problem (missing, unreadable, expired,
        not yet valid, wrong key, not signed by the CA, address not named).
    InputError
        The ``cryptography`` package is missing.
    """
    require_cryptography()
    from cryptography.hazmat.primitives import serialization

    now = now or dt.datetime.now(dt.timezone.utc)
    errors: list[FieldError] = []
    loaded: dict[str, Any] = {}
    for field in ("ca_certificate", "certificate", "private_key"):
        p = getattr(tls, field)
        loc = f"{where}.{field}"
        if p is None:
            errors.append(FieldError(loc, None, "not given"))
            continue
        path = Path(p)
        if not path.is_file():
            errors.append(FieldError(loc, str(path), f"no such file; {_REGEN_HINT}"))
            continue
        try:
            data = path.read_bytes()
        except OSError as exc:
            errors.append(FieldError(loc, str(path), f"cannot read it: {exc.strerror}"))
            continue
        try:
            if field == "private_key":
                loaded[field] = serialization.load_pem_private_key(data, password=None)
            else:
                loaded[field] = (path, require_cryptography().load_pem_x509_certificate(data))
        except (ValueError, TypeError) as exc:
            what = (
                "an unencrypted PEM private key" if field == "private_key" else "a PEM certificate"
            )
            errors.append(FieldError(loc, str(path), f"not {what} ({exc})"))
    infos: list[CertificateInfo] = []
    for field in ("ca_certificate", "certificate"):
        if field not in loaded:
            continue
        path, cert = loaded[field]
        info = _info(path, cert)
        infos.append(info)
        loc = f"{where}.{field}"
        if info.not_after <= now:
            errors.append(
                FieldError(
                    loc,
                    str(path),
                    f"certificate '{info.subject_cn}' expired on {_utc(info.not_after)}; "
                    f"{_REGEN_HINT}",
                )
            )
        elif info.not_before > now:
            errors.append(
                FieldError(
                    loc,
                    str(path),
                    f"certificate '{info.subject_cn}' is not valid before "
                    f"{_utc(info.not_before)} (is this machine's clock right?)",
                )
            )
        if field == "ca_certificate" and not info.is_ca:
            errors.append(FieldError(loc, str(path), "not a CA certificate (basicConstraints)"))
    if "certificate" in loaded and "private_key" in loaded:
        cert = loaded["certificate"][1]
        if cert.public_key().public_bytes(
            serialization.Encoding.DER, serialization.PublicFormat.SubjectPublicKeyInfo
        ) != loaded["private_key"].public_key().public_bytes(
            serialization.Encoding.DER, serialization.PublicFormat.SubjectPublicKeyInfo
        ):
            errors.append(
                FieldError(
                    f"{where}.private_key",
                    str(tls.private_key),
                    f"not the key of the certificate {tls.certificate}",
                )
            )
    if "certificate" in loaded and "ca_certificate" in loaded:
        cert = loaded["certificate"][1]
        ca = loaded["ca_certificate"][1]
        try:
            cert.verify_directly_issued_by(ca)
        except Exception:  # ValueError, TypeError or InvalidSignature, by cryptography version
            errors.append(
                FieldError(
                    f"{where}.certificate",
                    str(tls.certificate),
                    f"not signed by the CA {tls.ca_certificate} ('{_cn(ca.subject)}'); "
                    "peers will refuse it",
                )
            )
        if tls.verify_name:
            info = _info(loaded["certificate"][0], cert)
            for ep in listen:
                host = endpoint_host(ep)
                if host is None or _wildcard(host) or _covers(info.sans, host):
                    continue
                errors.append(
                    FieldError(
                        f"{where}.certificate",
                        str(tls.certificate),
                        f"does not name {host}, which this process listens on ({ep}); "
                        f"peers check it (names: {', '.join(info.sans) or 'none'}); "
                        "generate it with --host " + host,
                    )
                )
    if errors:
        raise ConfigError("TLS files", errors)
    return infos
