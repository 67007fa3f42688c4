# graspd on a GPU box: docker compose -f deploy/docker-compose.yml up -d
# Needs the NVIDIA Container Toolkit. Models come from ../models (mount your own folder there).
services:
  graspd:
    build:
      context: ..
      args:
        VARIANT: gpu
    image: graspd:gpu
    command: ["serve"]
    environment:
      GRASPD_MODELS: /models
      GRASPD_DEVICE: cuda
      GRASPD_WORKERS: "2"
      # Required: the key cells send (compose refuses to start without it; graspd refuses an empty one).
      GRASPD_API_KEY: ${GRASPD_API_KEY:?set GRASPD_API_KEY to the key the cells send}
    ports:
      - "8080:8080"
      - "50051:50051"
    volumes:
      - ../models:/models:ro
    restart: unless-stopped
    stop_grace_period: 15s
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8080/readyz', timeout=2)"]
      interval: 10s
      timeout: 3s
      start_period: 60s
      retries: 3
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: 1
              capabilities: [gpu]
