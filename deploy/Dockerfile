# One image for every Context-Nav service; the compose file picks the command.
#
# Online (a registry and PyPI reachable), from the repository root:
#   docker build -f deploy/Dockerfile -t contextnav:latest .
# Offline (no registry, nothing fetched inside the build): deploy/build-offline.sh makes a base image from
# Debian's packages (mmdebstrap + docker import) and a wheelhouse on the host, then runs
#   docker build --network none -f deploy/Dockerfile -t contextnav:latest \
#     --build-arg BASE_IMAGE=cnav-base:bookworm --build-arg APT_PACKAGES= \
#     --build-arg WHEELHOUSE=.cache/offline/wheelhouse --build-arg PIP_ARGS="--no-index --find-links /wheels" .
#
# Build arguments:
#   BASE_IMAGE    a Debian-family image with python3.11 (and its venv module) on PATH
#   APT_PACKAGES  system libraries installed with apt on top of BASE_IMAGE; empty: the base has them
#                 (libusb: open3d; EGL, libGL and Mesa's DRI drivers: the simulator's OpenGL renderer,
#                 llvmpipe without a GPU, else it ray casts; libgomp: torch; curl: the health checks)
#   WHEELHOUSE    a folder of the build context copied to /wheels in the build stage only
#   PIP_ARGS      extra pip arguments, e.g. "--no-index --find-links /wheels" to install only from it
#   EXTRAS        the project's extras (default all: the `sim` perception backend needs torch,
#                 transformers and sentence-transformers as well, so there is little to leave out)
# The dependencies' venv is built in a first stage and copied into the runtime stage, so neither the
# wheelhouse nor a pip cache ends up in the image; the code is installed on top without dependencies.
ARG BASE_IMAGE=python:3.11-slim

# ---- stage 1: the dependencies in a venv (cached until pyproject.toml changes) ----------------------
FROM ${BASE_IMAGE} AS deps
ARG EXTRAS=all
ARG PIP_ARGS=""
ARG WHEELHOUSE=deploy/no-wheels
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_ROOT_USER_ACTION=ignore
COPY ${WHEELHOUSE} /wheels
RUN python3.11 -m venv /opt/venv && /opt/venv/bin/pip install ${PIP_ARGS} "setuptools>=68" wheel
# On a GPU host with PyPI this pin resolves to the CUDA build of the same version; offline, to the CPU
# wheel the host put into the wheelhouse.
RUN /opt/venv/bin/pip install ${PIP_ARGS} torch==2.13.0
# Offline, the wheelhouse carries the resolved set as a lock (build-offline.sh): installed before
# pyproject.toml is seen, so an edit there that changes no dependency reinstalls nothing.
RUN if [ -f /wheels/requirements.lock ]; then /opt/venv/bin/pip install ${PIP_ARGS} -r /wheels/requirements.lock; fi
# The project's metadata alone (no packages yet): installs every dependency of the extras (offline: all
# there already), then the hollow project is removed again, so this layer does not change with the code.
COPY pyproject.toml README.md /src/
RUN /opt/venv/bin/pip install ${PIP_ARGS} "/src[${EXTRAS}]" && /opt/venv/bin/pip uninstall -y contextnav

# ---- stage 2: the runtime image ------------------------------------------------------------------------
FROM ${BASE_IMAGE}
ARG APT_PACKAGES="libusb-1.0-0 libgomp1 libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri curl"
ENV PYTHONUNBUFFERED=1 HF_HUB_OFFLINE=1 VIRTUAL_ENV=/opt/venv PATH=/opt/venv/bin:$PATH \
    PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_ROOT_USER_ACTION=ignore
RUN if [ -n "${APT_PACKAGES}" ]; then \
      apt-get update && apt-get install -y --no-install-recommends ${APT_PACKAGES} \
      && rm -rf /var/lib/apt/lists/*; \
    fi \
 && useradd --create-home --uid 10001 cnav \
 && mkdir -p /var/lib/contextnav/episodes && chown -R cnav:cnav /var/lib/contextnav
COPY --from=deps /opt/venv /opt/venv
# The code: a small layer on top, so a code change rebuilds only this (no index needed: no dependencies,
# and setuptools is already in the venv).
COPY pyproject.toml README.md /src/
COPY services /src/services
COPY contextnav /src/contextnav
COPY bench /src/bench
COPY stack /src/stack
RUN pip install --no-deps --no-build-isolation --no-index /src && rm -rf /src
USER cnav
WORKDIR /home/cnav
EXPOSE 7447 8000 8001 8002 8003 8004
CMD ["contextnav", "--help"]
