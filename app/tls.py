"""``up --tls``: a throw-away certificate authority and a router certificate for one run.

``prepare_tls(run_dir)`` makes ``RUN_DIR/tls/`` with ``ca.pem`` (the run's CA), ``router.pem``
and ``router.key`` (0600; subjectAltName ``IP:127.0.0.1, DNS:localhost``), signed by the CA
with the ``openssl`` command-line tool (no Python crypto package needed), and two Zenoh JSON5
config files: ``router.json5`` (``transport/link/tls/listen_certificate`` and
``listen_private_key``) for the router, ``client.json5`` (``root_ca_certificate``) for every
client. Checked with eclipse-zenoh 1.10.2: a client with the CA connects to
``tls/127.0.0.1:PORT``; one without it is refused (webpki's roots do not know the run's CA).
The CA's key is deleted once the router certificate is signed.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

from shapeform.errors import ShapeformError

__all__ = ["TlsError", "TlsRun", "prepare_tls", "tls_endpoint"]

DAYS = 2


class TlsError(ShapeformError, RuntimeError):
    """The certificates could not be made (the message says why)."""


@dataclass(frozen=True)
class TlsRun:
    """Paths of one run's TLS material."""

    directory: Path
    ca: Path
    certificate: Path
    private_key: Path
    router_config: Path
    client_config: Path


def tls_endpoint(endpoint: str) -> str:
    """``tcp/HOST:PORT`` -> ``tls/HOST:PORT`` (other endpoints are refused)."""
    proto, sep, address = endpoint.partition("/")
    if not sep or proto not in ("tcp", "tls"):
        raise TlsError(f"--tls needs a tcp/ or tls/ router endpoint, found {endpoint!r}")
    return f"tls/{address}"


def _openssl(*args: str, cwd: Path) -> None:
    exe = shutil.which("openssl")
    if exe is None:
        raise TlsError(
            "--tls needs the openssl command to make the run's certificates; none is on PATH"
        )
    proc = subprocess.run([exe, *args], cwd=cwd, capture_output=True, text=True, timeout=60)
    if proc.returncode != 0:
        raise TlsError(f"openssl {args[0]} failed: {proc.stderr.strip()[-300:]}")


def _write_json(path: Path, doc: dict[str, object]) -> None:
    path.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")


def prepare_tls(run_dir: Path) -> TlsRun:
    """Make the CA, the router certificate and both config files under ``run_dir/tls``."""
    d = Path(run_dir) / "tls"
    d.mkdir(parents=True, exist_ok=True)
    os.chmod(d, 0o700)
    (d / "san.cnf").write_text("subjectAltName=IP:127.0.0.1,DNS:localhost\n", encoding="utf-8")
    _openssl(
        "req",
        "-x509",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-keyout",
        "ca.key",
        "-out",
        "ca.pem",
        "-days",
        str(DAYS),
        "-subj",
        "/CN=shapeform run CA",
        cwd=d,
    )
    _openssl(
        "req",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-keyout",
        "router.key",
        "-out",
        "router.csr",
        "-subj",
        "/CN=localhost",
        cwd=d,
    )
    _openssl(
        "x509",
        "-req",
        "-in",
        "router.csr",
        "-CA",
        "ca.pem",
        "-CAkey",
        "ca.key",
        "-CAcreateserial",
        "-out",
        "router.pem",
        "-days",
        str(DAYS),
        "-extfile",
        "san.cnf",
        cwd=d,
    )
    for name in ("ca.key", "router.csr", "ca.srl", "san.cnf"):
        (d / name).unlink(missing_ok=True)
    os.chmod(d / "router.key", 0o600)
    run = TlsRun(
        d, d / "ca.pem", d / "router.pem", d / "router.key", d / "router.json5", d / "client.json5"
    )
    _write_json(
        run.router_config,
        {
            "transport": {
                "link": {
                    "tls": {
                        "listen_certificate": str(run.certificate),
                        "listen_private_key": str(run.private_key),
                    }
                }
            }
        },
    )
    _write_json(
        run.client_config, {"transport": {"link": {"tls": {"root_ca_certificate": str(run.ca)}}}}
    )
    return run
