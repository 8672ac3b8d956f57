# One image for every Context-Nav service; the compose file picks the command.
# Build from the repository root:  docker build -f deploy/Dockerfile -t contextnav:latest .
FROM python:3.11-slim

ARG EXTRAS=all
ENV PIP_NO_CACHE_DIR=1 PYTHONUNBUFFERED=1 HF_HUB_OFFLINE=1

# libusb: open3d needs it; EGL, libGL (glcontext loads both) and Mesa's DRI drivers: the simulator's
# OpenGL renderer (llvmpipe without a GPU; without them it ray casts); curl: health checks by hand.
RUN apt-get update \
 && apt-get install -y --no-install-recommends libusb-1.0-0 libgomp1 libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri curl \
 && rm -rf /var/lib/apt/lists/*

WORKDIR /app
# On a GPU host this pin resolves to the CUDA build of the same version.
RUN pip install torch==2.13.0
COPY pyproject.toml README.md ./
COPY services ./services
COPY contextnav ./contextnav
COPY bench ./bench
COPY stack ./stack
RUN pip install ".[${EXTRAS}]"

RUN useradd --create-home --uid 10001 cnav
USER cnav
EXPOSE 7447 8000 8001 8002 8003 8004
CMD ["contextnav", "--help"]
