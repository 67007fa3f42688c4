# graspd with compose; pick a profile:
#   GRASPD_API_KEY=... docker compose -f deploy/docker-compose.yml --profile gpu up -d --build
#       a GPU box (needs the NVIDIA Container Toolkit): the GPU image, one GPU reserved
#   GRASPD_API_KEY=... podman-compose -f deploy/docker-compose.yml --profile cpu up -d --build
#       any machine: the CPU image, no GPU reservation
# Models come from ../models (mount your own folder there). GRASPD_BASE: the image built on
# (default python:3.11-slim; deploy/base-image.sh makes one where no registry is reachable).
x-graspd: &graspd
  command: ["serve"]
  ports:
    - "8080:8080"
    - "50051:50051"
  volumes:
    - ../models:/models:ro
    - graspd-records:/var/lib/graspd
  restart: unless-stopped
  stop_grace_period: 15s
  healthcheck:
    test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8080/readyz', timeout=2)"]
    interval: 10s
    timeout: 3s
    start_period: 60s
    retries: 3

x-environment: &environment
  GRASPD_MODELS: /models
  GRASPD_WORKERS: "2"
  # Required: the key cells send (compose refuses to start without it; graspd refuses an empty one).
  GRASPD_API_KEY: ${GRASPD_API_KEY:?set GRASPD_API_KEY to the key the cells send}

services:
  graspd:
    <<: *graspd
    profiles: ["gpu"]
    build:
      context: ..
      args:
        VARIANT: gpu
        BASE: ${GRASPD_BASE:-python:3.11-slim}
    image: graspd:gpu
    environment:
      <<: *environment
      GRASPD_DEVICE: cuda
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: 1
              capabilities: [gpu]

  graspd-cpu:
    <<: *graspd
    profiles: ["cpu"]
    build:
      context: ..
      args:
        VARIANT: cpu
        BASE: ${GRASPD_BASE:-python:3.11-slim}
    image: graspd:cpu
    environment:
      <<: *environment
      GRASPD_DEVICE: cpu

volumes:
  graspd-records:  # the pick records (SQLite); the console's history survives a restart
