# syntax=docker/dockerfile:1
# One image for every VISC Fleet role: router, ingest, labelling worker, trainer, model server
# (and the edge agent on a vehicle that runs containers). The role is the `visc` subcommand:
#
#   docker build -f deploy/container/Dockerfile -t visc-fleet:0.1.0 .
#   docker run --rm visc-fleet:0.1.0 router --zenoh-config /etc/visc/zenoh/router.json5
#
# Build from the repository root. What is left out of the context is in Dockerfile.dockerignore
# beside this file (BuildKit reads it for this Dockerfile). Python packages come only from
# requirements.lock, every file hash-checked; torch is its CPU build, 2.13.0+cpu, which PyPI
# does not carry: the build gets it from PyTorch's CPU wheel index (PIP_EXTRA_INDEX_URL below; a
# mirror of it works too, e.g. --build-arg PIP_EXTRA_INDEX_URL=https://mirror.internal/whl/cpu).
ARG PYTHON_IMAGE=python:3.11-slim-bookworm
FROM ${PYTHON_IMAGE}

ARG PIP_EXTRA_INDEX_URL=https://download.pytorch.org/whl/cpu

ENV PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PATH=/opt/visc/.venv/bin:$PATH \
    VISC_DATA_DIR=/var/lib/visc \
    VISC_LOG_FORMAT=json

# System packages the product needs at run time: Mesa's EGL software renderer for the simulator's
# camera (moderngl). deploy/dev/install-sysdeps.sh lists the same, plus PostgreSQL, which the
# tests start and which runs as its own service (compose, Kubernetes) in a deployment, and
# openssl, which makes the fleet's certificates on the operator's machine.
RUN apt-get update \
 && apt-get install -y --no-install-recommends libegl1 libegl-mesa0 libgl1-mesa-dri \
 && rm -rf /var/lib/apt/lists/*

# The unprivileged user every role runs as; its state (spool, staging, file store, SQLite) lives
# under /var/lib/visc, a volume.
RUN groupadd --system --gid 10001 visc \
 && useradd --system --uid 10001 --gid visc --home-dir /var/lib/visc --no-create-home \
      --shell /usr/sbin/nologin visc \
 && install -d -o visc -g visc -m 0750 /var/lib/visc

# The same layout as a host install (deploy/systemd/ runs /opt/visc/.venv/bin/visc): the lock
# first, so code changes do not reinstall the packages.
WORKDIR /opt/visc
COPY requirements.lock ./
RUN python -m venv .venv \
 && .venv/bin/pip install -q --no-deps --require-hashes -r requirements.lock
COPY . .
# Editable, as `make venv` does: deploy/ (the Zenoh router template that `visc router
# credentials` fills in) stays beside the code.
RUN .venv/bin/pip install -q --no-deps --no-build-isolation -e . \
 && .venv/bin/pip check \
 && visc --version

USER 10001:10001
WORKDIR /var/lib/visc
VOLUME ["/var/lib/visc"]
# 7447 Zenoh (router), 9464 ingest health and metrics; the labeler worker and the model server
# have their own metrics ports (deploy/README.md, "Health, readiness and metrics").
EXPOSE 7447 9464
ENTRYPOINT ["visc"]
CMD ["--help"]
