"""What no registry can give here, built for the engine tests, and the images built from it.

No container registry is reachable from this machine or CI: ``python:3.11-slim`` and
``eclipse/zenoh`` cannot be pulled, and nothing inside a build can reach the package index.
So, clearly STAND-INS (not the images a user pulls):

* the base image: a Debian bookworm root filesystem (``deploy/standin/base-rootfs.sh``:
  debootstrap minbase + python3, pip, venv, ca-certificates) imported with ``docker
  import`` as :data:`BASE_IMAGE`; the project image is built FROM it with ``BASE_IMAGE``;
* the router image: the shapeform image with ``deploy/standin/zenohd`` as entrypoint
  (zenohd's ``-c FILE`` -> ``shapeform router --config FILE``), tagged as the official
  ``eclipse/zenoh:<pin>`` inside the private engine only, so that docker-compose.yml runs
  unchanged.

The project image itself is the real ``Dockerfile``, built offline by ``make image``: the
wheels of the pinned dependencies (``deploy/download-wheels.sh``, run on the host, which
reaches the package index) sit in ``deploy/wheels/`` of the build context. The context is
a snapshot of the working tree (``git ls-files --cached --others --exclude-standard``), so
the repository is never written to and the real ``.dockerignore`` applies.

The slow parts are cached outside the repository in :func:`cache_dir` (``$SHAPEFORM_DEPLOY_CACHE``,
else ``~/.cache/shapeform-deploy``), keyed by the scripts and pins that make them, and made
again from scratch when absent (CI on a fresh machine: debootstrap ~50 s, wheels a few s).
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import re
import shutil
import subprocess
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from shapeform.app.compose import zenoh_image

from shapeform import __version__
from tests.deploy.engine import DOCKER, Engine, EngineError
from tests.helpers import PYTHON, REPO

__all__ = [
    "BASE_IMAGE",
    "IMAGE",
    "ROUTER_IMAGE",
    "Built",
    "cache_dir",
    "standin_rootfs",
    "wheel_dir",
    "build_context",
    "build_images",
    "offline_line",
]

#: STAND-IN for python:3.11-slim (Debian's python3 3.11.2 on bookworm minbase).
BASE_IMAGE = "shapeform-standin/python:3.11-bookworm"
#: The project image, under the name docker-compose.yml uses by default.
IMAGE = f"shapeform:{__version__}"
#: STAND-IN for the official router image, under the name docker-compose.yml uses.
ROUTER_IMAGE = zenoh_image()
_ROOTFS_SCRIPT = REPO / "deploy" / "standin" / "base-rootfs.sh"
_WHEELS_SCRIPT = REPO / "deploy" / "download-wheels.sh"


def cache_dir() -> Path:
    """Where the slow stand-ins are kept between runs (outside the repository)."""
    explicit = os.environ.get("SHAPEFORM_DEPLOY_CACHE")
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "shapeform-deploy"


def _key(*paths: Path) -> str:
    digest = hashlib.sha256()
    for path in paths:
        digest.update(path.read_bytes())
    return digest.hexdigest()[:12]


@contextmanager
def _locked(cache: Path) -> Iterator[None]:
    """One builder at a time (two test runs may share the cache)."""
    cache.mkdir(parents=True, exist_ok=True)
    with open(cache / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def _drop_other(cache: Path, prefix: str, keep: Path) -> None:
    for old in cache.glob(f"{prefix}-*"):
        if old != keep:
            shutil.rmtree(old, ignore_errors=True) if old.is_dir() else old.unlink(missing_ok=True)


def standin_rootfs(cache: Path) -> tuple[Path, float | None]:
    """The STAND-IN base root filesystem tar (cached) and the seconds it took, None if cached."""
    target = cache / f"rootfs-{_key(_ROOTFS_SCRIPT)}.tar"
    with _locked(cache):
        if target.is_file():
            return target, None
        if shutil.which("debootstrap") is None:
            raise EngineError(
                f"no cached stand-in rootfs ({target}) and no debootstrap to make one "
                "(apt-get install debootstrap; .ci/run does)"
            )
        started = time.monotonic()
        result = subprocess.run(
            ["/bin/sh", str(_ROOTFS_SCRIPT), str(target)],
            capture_output=True,
            text=True,
            timeout=600,
        )
        if result.returncode != 0:
            raise EngineError(f"{_ROOTFS_SCRIPT} failed: {result.stderr[-2000:]}")
        _drop_other(cache, "rootfs", target)
        return target, time.monotonic() - started


def wheel_dir(cache: Path) -> tuple[Path, float | None]:
    """The wheels of the pinned dependencies (cached) and the seconds it took, None if cached."""
    key = _key(REPO / "pyproject.toml", REPO / "constraints.txt", _WHEELS_SCRIPT)
    target = cache / f"wheels-{key}"
    with _locked(cache):
        if target.is_dir() and any(target.glob("*.whl")):
            return target, None
        started = time.monotonic()
        partial = cache / f".wheels-{key}.partial"
        shutil.rmtree(partial, ignore_errors=True)
        result = subprocess.run(
            ["/bin/sh", str(_WHEELS_SCRIPT), str(partial)],
            capture_output=True,
            text=True,
            timeout=600,
            env={**os.environ, "PYTHON": PYTHON},
        )
        if result.returncode != 0:
            raise EngineError(f"{_WHEELS_SCRIPT} failed: {result.stderr[-2000:]}")
        shutil.rmtree(target, ignore_errors=True)
        partial.rename(target)
        _drop_other(cache, "wheels", target)
        return target, time.monotonic() - started


def build_context(dest: Path, wheels: Path) -> Path:
    """A snapshot of the working tree (as a fresh clone holds it) with the wheels added."""
    listed = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        capture_output=True,
        check=True,
        cwd=REPO,
    ).stdout.decode()
    for rel in filter(None, listed.split("\0")):
        source = REPO / rel
        if not source.is_file():  # deleted in the working tree, not yet in the index
            continue
        target = dest / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(source, target)
    for wheel in wheels.glob("*.whl"):
        shutil.copy2(wheel, dest / "deploy" / "wheels" / wheel.name)
    return dest


@dataclass(frozen=True)
class Built:
    """The images of a module, with what their builds measured."""

    rootfs_s: float | None  # s to debootstrap the stand-in rootfs; None: taken from the cache
    wheels_s: float | None  # s to download the wheels; None: taken from the cache
    import_s: float
    build_s: float  # s of the project image's build (offline)
    router_s: float
    image_bytes: int
    build_log: str
    wheel_count: int


def _size(engine: Engine, image: str) -> int:
    return int(engine.docker("image", "inspect", "--format", "{{.Size}}", image).stdout)


def build_images(engine: Engine, workdir: Path) -> Built:
    """Import the stand-in base, build the project image offline and the stand-in router."""
    cache = cache_dir()
    rootfs, rootfs_s = standin_rootfs(cache)
    wheels, wheels_s = wheel_dir(cache)
    started = time.monotonic()
    engine.docker(
        "import",
        "--change",
        'CMD ["python3"]',
        "--change",
        "LABEL org.opencontainers.image.description=STAND-IN-for-python:3.11-slim",
        str(rootfs),
        BASE_IMAGE,
        timeout=300,
    )
    import_s = time.monotonic() - started
    context = build_context(workdir / "context", wheels)
    started = time.monotonic()
    make = ["make", "-C", str(context), "image", f"DOCKER={DOCKER}", f"BASE_IMAGE={BASE_IMAGE}"]
    build = engine.run([*make, f"IMAGE={IMAGE}"], timeout=900)
    build_s = time.monotonic() - started
    started = time.monotonic()
    engine.docker(
        "build",
        "--build-arg",
        f"SHAPEFORM_IMAGE={IMAGE}",
        "-f",
        str(REPO / "deploy" / "standin" / "router.Dockerfile"),
        "-t",
        ROUTER_IMAGE,
        str(REPO / "deploy" / "standin"),
        timeout=300,
    )
    router_s = time.monotonic() - started
    return Built(
        rootfs_s=rootfs_s,
        wheels_s=wheels_s,
        import_s=import_s,
        build_s=build_s,
        router_s=router_s,
        image_bytes=_size(engine, IMAGE),
        build_log=build.stdout,
        wheel_count=len(list(wheels.glob("*.whl"))),
    )


def offline_line(build_log: str) -> str | None:
    """The Dockerfile's ``offline: ...`` / ``online: ...`` line from a build log."""
    match = re.search(r"^(offline|online): .*$", build_log, re.MULTILINE)
    return match.group(0) if match else None
