# Each service in its own container plus a Zenoh router; the same topology as `hang up`,
# spread over containers (or machines: point HANGING_ZENOH_CONNECT at the router's address).
x-service: &service
  image: hanging-around:latest
  build: { context: .., dockerfile: deploy/Dockerfile }
  depends_on: [router]
  restart: unless-stopped
  volumes: [hanging-var:/app/var]
  environment:
    HANGING_ZENOH_MODE: client
    HANGING_ZENOH_CONNECT: tcp/router:7447
    HANGING_ROBOT: sim_0

services:
  router:
    image: hanging-around:latest
    build: { context: .., dockerfile: deploy/Dockerfile }
    command: [hanging-router, --zenoh-config, deploy/zenoh/router.json5, --listen, "tcp/0.0.0.0:7447"]
    ports: ["7447:7447"]
    restart: unless-stopped
  sim:
    <<: *service
    command: [hanging-sim]
  perception:
    <<: *service
    command: [hanging-perception]
  reasoning:
    <<: *service
    command: [hanging-reasoning]
  part_learning:
    <<: *service
    command: [hanging-part-learning]
  pose_solver:
    <<: *service
    command: [hanging-pose-solver]

volumes:
  hanging-var: {}
