# One image for every fsnet service: `docker run fsnet:<version> fsnet <subcommand> ...`.
# Built from pyproject.toml; runs as a non-root user; no secrets baked in.
#
#   docker build -f docker/Dockerfile -t fsnet:0.1.0 .
#   docker build -f docker/Dockerfile --build-arg TORCH_INDEX_URL=<a CPU wheel index> -t fsnet:0.1.0-cpu .
ARG PYTHON_VERSION=3.11.7

FROM python:${PYTHON_VERSION}-slim-bookworm AS base
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PYOPENGL_PLATFORM=egl
# g++ builds the fused 3DGC CPU kernels on first use (shared/model/native), about a second.
# EGL through libglvnd: Mesa on the CPU; on NVIDIA hosts the container toolkit injects the vendor
# library when NVIDIA_DRIVER_CAPABILITIES includes "graphics", and the vendor file below selects it.
RUN apt-get update \
 && apt-get install -y --no-install-recommends libegl1 libgl1 libgl1-mesa-dri libegl-mesa0 libgomp1 wget g++ \
 && rm -rf /var/lib/apt/lists/*
COPY docker/10_nvidia.json /usr/share/glvnd/egl_vendor.d/10_nvidia.json

FROM base AS deps
ARG TORCH_VERSION=2.14.1
ARG TORCHVISION_VERSION=0.29.1
ARG TORCH_INDEX_URL=""
# torch and torchvision first, a matching pair in their own layer: by far the largest, and the least
# often changed.
RUN if [ -n "$TORCH_INDEX_URL" ]; then \
      pip install --index-url "$TORCH_INDEX_URL" torch==${TORCH_VERSION} torchvision==${TORCHVISION_VERSION}; \
    else pip install torch==${TORCH_VERSION} torchvision==${TORCHVISION_VERSION}; fi
COPY pyproject.toml README.md /src/
# Install only the dependencies (from pyproject.toml) so that code changes do not rebuild this layer.
RUN python - <<'PY'
import subprocess, sys, tomllib
deps = tomllib.load(open("/src/pyproject.toml", "rb"))["project"]["dependencies"]
subprocess.check_call([sys.executable, "-m", "pip", "install", *deps])
PY

FROM deps AS app
COPY setup.py /src/setup.py
COPY shared /src/shared
COPY services /src/services
COPY tools /src/tools
RUN pip install --no-deps /src && rm -rf /src
RUN useradd --create-home --uid 1000 fsnet && mkdir -p /runs /data && chown fsnet:fsnet /runs /data
USER fsnet
WORKDIR /home/fsnet
# The shipped default model: a non-editable install cannot find it beside its source, so FSNET_MODELS_DIR
# says where it is for `fsnet serve` and `fsnet eval --checkpoint default`.
COPY --chown=fsnet:fsnet models /home/fsnet/models
ENV FSNET_MODELS_DIR=/home/fsnet/models/default
ENTRYPOINT []
CMD ["fsnet", "--help"]
