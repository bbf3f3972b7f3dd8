# CPU image of scar3d: the API (`scar3d serve`), workers (`scar3d worker`) and migrations
# (`scar3d db upgrade`). Build from the repository root:
#   docker build -f docker/Dockerfile -t scar3d:cpu .
FROM python:3.11-slim-bookworm

ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 \
    SCAR3D_DATA_DIR=/var/lib/scar3d

RUN apt-get update \
    && apt-get install -y --no-install-recommends libgl1 libglib2.0-0 libgomp1 curl procps \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /opt/scar3d
COPY pyproject.toml README.md ./
COPY scar3d_core ./scar3d_core
COPY service ./service
COPY migrations ./migrations
# The CPU build of PyTorch first, so the project's pin does not pull a CUDA build.
RUN pip install --index-url https://download.pytorch.org/whl/cpu torch==2.13.0 \
    && pip install -e '.[postgres,s3]'

RUN useradd --system --uid 10001 --home-dir /var/lib/scar3d --create-home scar3d \
    && chown -R scar3d /opt/scar3d
USER scar3d

EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=5s --start-period=60s --retries=3 \
    CMD curl -fsS http://127.0.0.1:8000/v1/healthz || exit 1
CMD ["scar3d", "serve", "--host", "0.0.0.0", "--port", "8000"]
