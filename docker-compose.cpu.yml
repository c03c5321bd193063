# CPU-only override: no GPU reservation, the cpu preset, fewer frames per second.
#   docker compose -f docker-compose.yml -f docker-compose.cpu.yml up
services:
  render-0:
    command: ["fsnet", "render", "--source", "render-0", "--seed", "1", "--worker", "0", "--fps", "2"]
  render-1:
    command: ["fsnet", "render", "--source", "render-1", "--seed", "1", "--worker", "1", "--fps", "2"]
  train:
    command: ["fsnet", "train", "--preset", "cpu", "--out", "/runs/compose", "--subscribe", "fsnet/frames/**",
              "--steps", "20000", "--checkpoint-every", "200", "--resume", "--device", "cpu"]
    deploy: !reset {}
