# syntax=docker/dockerfile:1
# aural-servo in a container. Build from the repository root:
#   docker build -f deploy/Dockerfile -t aural-servo .
# Run: see deploy/README.md ("Docker").
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PATH=/opt/aural-servo/venv/bin:$PATH \
    NUMBA_CACHE_DIR=/var/lib/aural-servo/numba-cache

# PortAudio for sounddevice (live capture). Every other dependency is a wheel from PyPI.
RUN apt-get update \
    && apt-get install -y --no-install-recommends libportaudio2 \
    && rm -rf /var/lib/apt/lists/*

# A non-root system user, in group audio for /dev/snd.
RUN useradd --system --user-group --groups audio --create-home \
        --home-dir /var/lib/aural-servo --shell /usr/sbin/nologin aural-servo

# The package, in the same venv path as the systemd units use. EXTRAS=fftw adds pyFFTW (FFTW is
# GPL-licensed; ~1.4x less CPU in the front-end at 48 kHz): docker build --build-arg EXTRAS=fftw ...
ARG EXTRAS=""
COPY pyproject.toml README.md /src/
COPY service /src/service
COPY adapters /src/adapters
RUN python -m venv /opt/aural-servo/venv \
    && /opt/aural-servo/venv/bin/pip install "/src${EXTRAS:+[$EXTRAS]}" \
    && rm -rf /src

# The shipped Zenoh configurations, at the paths the documentation uses (read-only).
COPY deploy/zenoh /etc/aural-servo/zenoh

USER aural-servo
WORKDIR /var/lib/aural-servo
VOLUME ["/var/lib/aural-servo"]
ENTRYPOINT ["aural-servo"]
CMD ["--help"]
