"""Example certificates and the checks that refuse bad ones before a session opens."""

from __future__ import annotations

import datetime as dt
import json
import stat
from pathlib import Path

import pytest

pytest.importorskip("cryptography")

from cryptography import x509

from daemon.cli import main
from daemon.errors import ConfigError, InputError
from daemon.transport.certs import (
    check_tls_files,
    generate_certificates,
    read_certificate,
)
from daemon.transport.settings import TlsConfig

UTC = dt.timezone.utc


def _tls(folder: Path, name: str, ca: Path | None = None, key: Path | None = None) -> TlsConfig:
    return TlsConfig(
        enabled=True,
        ca_certificate=ca or folder / "ca.pem",
        certificate=folder / f"{name}.pem",
        private_key=key or folder / f"{name}.key",
    )


def test_generated_set_is_a_ca_and_signed_leaves(tmp_path: Path) -> None:
    res = generate_certificates(tmp_path / "c", ["supervisor", "rig"], ["127.0.0.1", "bench-a"])
    assert set(res.certificates) == {"supervisor", "rig"}
    ca = read_certificate(res.ca_certificate)
    assert ca.is_ca and ca.subject_cn == ca.issuer_cn == "rths bench CA"
    for name, (cert, key) in res.certificates.items():
        info = read_certificate(cert)
        assert info.subject_cn == name and info.issuer_cn == "rths bench CA" and not info.is_ca
        assert set(info.sans) == {"127.0.0.1", "bench-a"}
        assert 364 < info.days_left() <= 365
        assert stat.S_IMODE(key.stat().st_mode) == 0o600
        leaf = x509.load_pem_x509_certificate(cert.read_bytes())
        leaf.verify_directly_issued_by(
            x509.load_pem_x509_certificate(res.ca_certificate.read_bytes())
        )
        # both sides of a mutual-TLS link
        eku = leaf.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
        assert {o.dotted_string for o in eku} == {"1.3.6.1.5.5.7.3.1", "1.3.6.1.5.5.7.3.2"}
        infos = check_tls_files(_tls(res.folder, name), ["tls/127.0.0.1:7447", "tls/0.0.0.0:1"])
        assert [i.subject_cn for i in infos] == ["rths bench CA", name]
    assert stat.S_IMODE(res.ca_key.stat().st_mode) == 0o600  # type: ignore[union-attr]


def test_existing_files_are_kept_unless_overwrite(tmp_path: Path) -> None:
    generate_certificates(tmp_path, ["rig"])
    before = (tmp_path / "rig.pem").read_bytes()
    with pytest.raises(InputError, match="would overwrite"):
        generate_certificates(tmp_path, ["rig"])
    assert (tmp_path / "rig.pem").read_bytes() == before
    generate_certificates(tmp_path, ["rig"], overwrite=True)
    assert (tmp_path / "rig.pem").read_bytes() != before


def test_an_existing_ca_signs_a_new_machine(tmp_path: Path) -> None:
    first = generate_certificates(tmp_path / "a", ["supervisor"])
    more = generate_certificates(
        tmp_path / "b", ["rig"], ca_certificate=first.ca_certificate, ca_key=first.ca_key
    )
    check_tls_files(_tls(tmp_path / "b", "rig", ca=first.ca_certificate))
    assert not (tmp_path / "b" / "ca.pem").exists() and more.ca_key is None


@pytest.mark.parametrize(
    ("names", "match"),
    [
        ([], "at least one"),
        (["a/b"], "plain file name"),
        (["ca"], "CA's own"),
        (["x", "x"], "twice"),
    ],
)
def test_bad_names_are_refused(tmp_path: Path, names: list[str], match: str) -> None:
    with pytest.raises(InputError, match=match):
        generate_certificates(tmp_path, names)
    assert not list(tmp_path.iterdir())


def test_expired_certificate_is_refused_with_the_date(tmp_path: Path) -> None:
    past = dt.datetime(2024, 1, 1, tzinfo=UTC)
    generate_certificates(tmp_path, ["rig"], days=30, now=past)
    with pytest.raises(ConfigError) as exc:
        check_tls_files(_tls(tmp_path, "rig"))
    text = str(exc.value)
    assert "zenoh.tls.certificate" in text and "zenoh.tls.ca_certificate" in text
    assert "expired on 2024-01-30" in text and "rths certs generate" in text


def test_not_yet_valid_certificate_is_refused(tmp_path: Path) -> None:
    generate_certificates(tmp_path, ["rig"], now=dt.datetime.now(UTC) + dt.timedelta(days=3))
    with pytest.raises(ConfigError, match="not valid before"):
        check_tls_files(_tls(tmp_path, "rig"))


def test_mismatched_key_and_foreign_ca_are_refused(tmp_path: Path) -> None:
    a = generate_certificates(tmp_path / "a", ["rig", "supervisor"])
    b = generate_certificates(tmp_path / "b", ["rig"])
    with pytest.raises(ConfigError, match="not the key of the certificate"):
        check_tls_files(_tls(a.folder, "rig", key=a.certificates["supervisor"][1]))
    with pytest.raises(ConfigError, match="not signed by the CA"):
        check_tls_files(_tls(a.folder, "rig", ca=b.ca_certificate))
    leaf_as_ca = _tls(a.folder, "rig", ca=a.certificates["supervisor"][0])
    with pytest.raises(ConfigError, match="not a CA certificate"):
        check_tls_files(leaf_as_ca)


def test_listen_address_must_be_named_by_the_certificate(tmp_path: Path) -> None:
    generate_certificates(tmp_path, ["rig"], ["127.0.0.1"])
    tls = _tls(tmp_path, "rig")
    with pytest.raises(ConfigError, match=r"does not name 10\.1\.2\.3.*--host 10\.1\.2\.3"):
        check_tls_files(tls, ["tls/10.1.2.3:7447"])
    check_tls_files(tls.model_copy(update={"verify_name": False}), ["tls/10.1.2.3:7447"])


def test_missing_and_garbage_files(tmp_path: Path) -> None:
    generate_certificates(tmp_path, ["rig"])
    (tmp_path / "rig.pem").write_text("not a certificate\n")
    (tmp_path / "ca.pem").unlink()
    with pytest.raises(ConfigError) as exc:
        check_tls_files(_tls(tmp_path, "rig"))
    text = str(exc.value)
    assert "ca_certificate" in text and "no such file" in text
    assert "certificate" in text and "not a PEM certificate" in text


def test_cli_generate_and_show(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "certs"
    argv = ["certs", "generate", "--out", str(out), "--name", "rig", "--host", "10.9.0.2"]
    assert main([*argv, "--days", "10", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert set(res["certificates"]) == {"rig"}
    assert main(["certs", "show", str(out / "rig.pem"), "--json"]) == 0
    (info,) = json.loads(capsys.readouterr().out)
    assert info["subject_cn"] == "rig" and info["sans"] == ["10.9.0.2"]
    assert 9.9 < info["days_left"] <= 10
    assert main(argv) == 2  # exists: refused, exit 2
    assert "would overwrite" in capsys.readouterr().err
    assert main(["certs", "show", str(out / "nope.pem")]) == 2
