# Lineup: one image for the API (`lineup api`) and the workers (`lineup worker`).
#   docker build -t lineup .
# The CPU build of torch is installed first from PyTorch's CPU index, so the image does
# not pull CUDA libraries it cannot use on a CPU node.
FROM python:3.11-slim

ENV PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    LINEUP_CACHE_DIR=/data \
    MPLBACKEND=Agg

RUN useradd --create-home --uid 10001 lineup && mkdir -p /data && chown lineup /data

WORKDIR /app
RUN pip install "torch>=2.2" --index-url https://download.pytorch.org/whl/cpu
COPY pyproject.toml README.md ./
COPY lineup ./lineup
COPY lineup_client ./lineup_client
COPY jobs ./jobs
COPY service ./service
COPY worker ./worker
RUN pip install ".[s3]"

USER lineup
VOLUME ["/data"]
EXPOSE 8000
# overridden per service in docker-compose.yml (`lineup worker` for the workers)
CMD ["lineup", "api", "--host", "0.0.0.0", "--port", "8000"]
