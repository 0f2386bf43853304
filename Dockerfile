# One image for every Python process of shapeform (coordinator, agent, localizer, bridge,
# recorder, ping); the router runs the official eclipse/zenoh image (docker-compose.yml).
#   make image                                  (= docker build -t shapeform:<version> .)
#   docker run --rm shapeform:0.1.0 simulate /scenarios/paper-e1.toml   (mount the file)
#
# Without internet (field teams): put the wheels of the pinned dependencies in
# deploy/wheels/ on a connected machine (deploy/download-wheels.sh deploy/wheels) and build
# as above: with any *.whl there, pip installs from that directory only (--no-index) and
# says "offline" in the build log; with none it installs from the package index.
# BASE_IMAGE swaps the base for a local image holding python3.11 with pip and venv (e.g.
# one imported with `docker import` when no registry is reachable); WHEELS names another
# wheel directory inside the build context.
ARG BASE_IMAGE=python:3.11-slim

# --- build: the pinned install into a venv; the wheels never reach the final image ------
FROM ${BASE_IMAGE} AS build
ARG WHEELS=deploy/wheels
ENV PYTHONDONTWRITEBYTECODE=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_ROOT_USER_ACTION=ignore
COPY ${WHEELS}/ /wheels/
# A venv, so that the same steps work on python:3.11-slim and on a Debian python3
# (EXTERNALLY-MANAGED); /usr/local/bin/pip-pinned is pip with the index or the wheels.
RUN python -m venv /opt/shapeform \
 && if ls /wheels/*.whl >/dev/null 2>&1; then \
      echo "offline: installing from the $(ls /wheels/*.whl | wc -l) wheels in ${WHEELS} only"; \
      printf '#!/bin/sh\nexec /opt/shapeform/bin/pip install --no-index --find-links /wheels "$@"\n' \
        > /usr/local/bin/pip-pinned; \
    else \
      echo "online: installing from the package index (no wheels in ${WHEELS})"; \
      printf '#!/bin/sh\nexec /opt/shapeform/bin/pip install "$@"\n' > /usr/local/bin/pip-pinned; \
    fi \
 && chmod 0755 /usr/local/bin/pip-pinned

WORKDIR /src
# Dependencies first (their own layer, rebuilt only when the pins change), with the pins.
COPY pyproject.toml constraints.txt README.md ./
RUN python -c "import tomllib; print('\n'.join(tomllib.load(open('pyproject.toml', 'rb'))['project']['dependencies']))" > /tmp/requirements.txt \
 && pip-pinned -c constraints.txt -r /tmp/requirements.txt

# The project itself, with the same pins.
COPY formation ./formation
COPY protocols ./protocols
COPY runtime ./runtime
COPY scenario ./scenario
COPY agent ./agent
COPY coordinator ./coordinator
COPY localizer ./localizer
COPY bridge ./bridge
COPY recorder ./recorder
COPY recording ./recording
COPY viewer ./viewer
COPY app ./app
COPY shapeform ./shapeform
COPY scenarios ./scenarios
RUN pip-pinned -c constraints.txt . \
 && /opt/shapeform/bin/shapeform --help >/dev/null

# --- the image: the base, the venv, a non-root user --------------------------------------
FROM ${BASE_IMAGE}
ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_ROOT_USER_ACTION=ignore \
    MPLBACKEND=Agg \
    PATH=/opt/shapeform/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin
COPY --from=build /opt/shapeform /opt/shapeform

# A fixed non-root uid (10001) so that secret files and bind mounts can be granted to it.
# /runs is where the recorder writes; compose mounts the named volume `runs` there (no
# VOLUME here: it left an anonymous volume per container that `down -v` did not remove).
RUN groupadd --system --gid 10001 shapeform \
 && useradd --system --uid 10001 --gid 10001 --create-home --home-dir /home/shapeform \
      --shell /usr/sbin/nologin shapeform \
 && mkdir -p /runs \
 && chown 10001:10001 /runs

USER 10001:10001
WORKDIR /runs

ENTRYPOINT ["shapeform"]
CMD ["--help"]
