# Override for a host without an NVIDIA GPU (and without model weights): perception runs the `sim`
# backend (the simulator's ground-truth masks, labelled as such in every report) on the CPU.
#   docker compose -f deploy/docker-compose.yml -f deploy/docker-compose.cpu.yml up -d
services:
  perception:
    environment:
      CNAV_PERCEPTION_BACKEND: sim
      CNAV_PERCEPTION_DEVICE: cpu
    # No GPU reservation (a host without the NVIDIA runtime refuses the container otherwise) and no
    # ./weights bind mount (the engine would create an empty deploy/weights folder as root).
    deploy: !reset {}
    volumes: !reset []
