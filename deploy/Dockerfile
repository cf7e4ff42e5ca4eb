# One image for every service; the compose file picks the entry point.
FROM python:3.11-slim-bookworm
RUN apt-get update && apt-get install -y --no-install-recommends make build-essential \
      libusb-1.0-0 libvulkan1 libgl1 libglib2.0-0 && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY . /app
RUN bash tools/setup.sh
ENV PATH=/app/.venv/bin:$PATH
