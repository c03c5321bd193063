# The training pipeline: zenoh router, two render workers, a GPU trainer, and the inference service.
#
#   docker compose up                                                  # NVIDIA GPU host
#   docker compose -f docker-compose.yml -f docker-compose.cpu.yml up  # any machine, CPU only
#
# Every zenoh endpoint is explicit: multicast scouting does not cross container networks.
#
# Model announcements are signed: compose reads the key pair from .env beside this file, made once with
#   docker compose run --rm --no-deps infer fsnet keygen > .env      (or: fsnet keygen > .env)
# The trainer gets the private key, the inference service the public key (docs/inference.md, Threat model).
name: fsnet

x-fsnet: &fsnet
  image: fsnet:0.1.0
  build:
    context: .
    dockerfile: docker/Dockerfile
  restart: unless-stopped
  environment: &fsnet-env
    FSNET_ZENOH_MODE: client
    FSNET_ZENOH_CONNECT: tcp/zenohd:7447
    PYOPENGL_PLATFORM: egl
  depends_on:
    zenohd:
      condition: service_healthy

x-render-env: &render-env
  <<: *fsnet-env
  # EGL on the GPU when the host has one; Mesa on the CPU otherwise.
  NVIDIA_DRIVER_CAPABILITIES: graphics,compute,utility

services:
  zenohd:
    # Pinned to the version of the eclipse-zenoh Python package in pyproject.toml.
    image: eclipse/zenoh:1.10.2
    restart: unless-stopped
    command: ["--no-multicast-scouting", "-l", "tcp/0.0.0.0:7447", "--rest-http-port", "8000"]
    environment:
      RUST_LOG: info
    healthcheck:
      # The REST plugin maps @/local to the router's own id.
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1:8000/@/local/router"]
      interval: 5s
      timeout: 3s
      retries: 12
      start_period: 5s

  render-0:
    <<: *fsnet
    environment: *render-env
    command: ["fsnet", "render", "--source", "render-0", "--seed", "1", "--worker", "0", "--fps", "10"]

  render-1:
    <<: *fsnet
    environment: *render-env
    command: ["fsnet", "render", "--source", "render-1", "--seed", "1", "--worker", "1", "--fps", "10"]

  train:
    <<: *fsnet
    environment:
      <<: *fsnet-env
      FSNET_MODEL_SIGNING_KEY: "${FSNET_MODEL_SIGNING_KEY:?make a key pair first with fsnet keygen > .env}"
    command: ["fsnet", "train", "--preset", "paper", "--out", "/runs/compose", "--subscribe", "fsnet/frames/**",
              "--steps", "150000", "--checkpoint-every", "1000", "--resume", "--device", "cuda", "--bf16"]
    volumes:
      - runs:/runs
    healthcheck:
      # The run folder exists once the trainer has started its run: the inference service serves that folder.
      test: ["CMD", "test", "-f", "/runs/compose/train_config.json"]
      interval: 5s
      timeout: 3s
      retries: 60
      start_period: 30s
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: 1
              capabilities: [gpu]

  infer:
    <<: *fsnet
    environment:
      <<: *fsnet-env
      FSNET_MODEL_VERIFY_KEY: "${FSNET_MODEL_VERIFY_KEY:?make a key pair first with fsnet keygen > .env}"
    command: ["fsnet", "serve", "--host", "0.0.0.0", "--port", "8000", "--subscribe", "fsnet/frames/**",
              "--checkpoint", "/runs/compose"]
    depends_on:
      zenohd:
        condition: service_healthy
      # --checkpoint must name an existing folder: on a fresh volume the trainer makes it.
      train:
        condition: service_healthy
    ports:
      - "8000:8000"
    volumes:
      - runs:/runs:ro
    healthcheck:
      test: ["CMD", "python", "-c",
             "import urllib.request,sys; sys.exit(urllib.request.urlopen('http://127.0.0.1:8000/v2/health/ready').status != 200)"]
      interval: 10s
      timeout: 5s
      retries: 30
      start_period: 60s

volumes:
  runs:
