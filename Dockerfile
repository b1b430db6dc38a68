# One image for every footstep service: `docker run IMAGE service planner --connect tcp/router:7447`.
FROM python:3.11-slim-bookworm

# The shared libraries open3d loads at import time.
RUN apt-get update \
 && apt-get install -y --no-install-recommends libusb-1.0-0 libgomp1 libgl1 libegl1 libx11-6 \
 && rm -rf /var/lib/apt/lists/*

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

WORKDIR /opt/footstep

# Dependencies first, so a source change does not reinstall numpy, open3d and rerun.
COPY pyproject.toml setup.py README.md LICENSE ./
RUN mkdir common services schemas config \
 && touch common/__init__.py services/__init__.py \
 && pip install . \
 && pip uninstall -y footstep-planning \
 && rm -rf common services schemas config build *.egg-info

# The code; schemas/ and config/ ship inside the package (common/_data), so a plain install is enough
# and the sources are removed again afterwards. The planner's numba kernels are compiled into the image (numba's
# cache beside the installed sources), and the shipped robots' step tables built into the shared cache
# (FOOTSTEP_CACHE_DIR, not the state volume: they depend only on code and parameters), so no container start or
# first plan spends seconds on either.
ENV FOOTSTEP_CACHE_DIR=/opt/footstep/cache
COPY common ./common
COPY services ./services
COPY schemas ./schemas
COPY config ./config
RUN pip install --no-deps . \
 && rm -rf common services schemas config build *.egg-info \
 && footstep --help >/dev/null \
 && python -m services.planner.precompile

# Durable state, per namespace (STATE/{namespace}/{service}: parameter-set updates, active sets, terrain maps);
# a named volume in compose.
RUN mkdir -p /var/lib/footstep
ENV FOOTSTEP_STATE_DIR=/var/lib/footstep
VOLUME ["/var/lib/footstep"]

ENTRYPOINT ["footstep"]
CMD ["--help"]
