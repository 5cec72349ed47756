# Lineup: one image for the API (`lineup api`) and the workers (`lineup worker`).
#   docker build -t lineup .
# torch is pinned to the version scripts/install.sh pins (TORCH_VERSION below; a test
# keeps the two equal) and installed first, as the CPU build from PyTorch's CPU index,
# so the image does not pull CUDA libraries it cannot use on a CPU node. The image
# holds the server packages only; the Python client (lineup_client/) is its own
# distribution and is not installed here.
#
# Everything a browser loads comes from inside the image, nothing from a CDN: the
# studio's three.js from the npm registry in the build stage below (pinned by
# package-lock.json; the test-only devDependencies are left out), /docs and /redoc
# from the fastapi-offline wheel's Swagger UI and ReDoc bundles (a Python dependency).

# ---- stage 1: the studio's browser assets
FROM node:22-slim AS studio-assets
WORKDIR /assets
COPY package.json package-lock.json ./
RUN npm ci --omit=dev --no-audit --no-fund

# ---- stage 2: the Python image
FROM python:3.11-slim

ENV PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    LINEUP_CACHE_DIR=/data \
    MPLBACKEND=Agg \
    LINEUP_NODE_MODULES=/app/node_modules

# OpenCASCADE (the cad extra: STEP / IGES uploads) links libGL and libX11 even when
# it never draws; the slim image has neither
RUN apt-get update && apt-get install -y --no-install-recommends libgl1 libx11-6 \
    && rm -rf /var/lib/apt/lists/*
RUN useradd --create-home --uid 10001 lineup && mkdir -p /data && chown lineup /data

WORKDIR /app
ARG TORCH_VERSION=2.13.0
RUN pip install "torch==${TORCH_VERSION}" --index-url https://download.pytorch.org/whl/cpu
COPY pyproject.toml README.md ./
COPY lineup ./lineup
COPY jobs ./jobs
COPY service ./service
COPY worker ./worker
COPY lineup_server ./lineup_server
# all = server + neural + cad + render (the workers run stylizations and their plots);
# s3: the artifact store in MinIO / S3 (docker-compose.yml)
RUN pip install ".[all,s3]"
# service/studio_mount.py serves node_modules/three from LINEUP_NODE_MODULES
COPY --from=studio-assets /assets/node_modules ./node_modules

USER lineup
VOLUME ["/data"]
EXPOSE 8000
# overridden per service in docker-compose.yml (`lineup worker` for the workers)
CMD ["lineup", "api", "--host", "0.0.0.0", "--port", "8000"]
