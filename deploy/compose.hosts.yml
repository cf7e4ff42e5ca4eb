# The two-host topology of deploy/graph.yml `hosts:` in containers: network h1 is the robot's
# computer (simulation, perception), network h2 the other machine (reasoning, part learning,
# pose solving). Each host has its own router; its services reach only that router, as
# clients; the two routers link over the `link` network (router_h2 connects to router_h1),
# so everything between hosts goes router to router, as `hang up --host h1|h2` does.
#   docker compose -f deploy/compose.hosts.yml up
# var/ (models, exemplars, grown ontology) is one volume both hosts mount: perception loads
# the model part learning announces by path. tests/faults/test_multihost_demo.py checks this
# file against graph.yml and runs the same split in two network namespaces.
x-image: &image
  image: hanging-around:latest
  build: { context: .., dockerfile: deploy/Dockerfile }
  restart: unless-stopped

x-on-h1: &on_h1
  <<: *image
  depends_on: [router_h1]
  networks: [h1]
  volumes: [hanging-var:/app/var]
  environment:
    HANGING_ZENOH_MODE: client
    HANGING_ZENOH_CONNECT: tcp/router_h1:7447
    HANGING_ROBOT: sim_0

x-on-h2: &on_h2
  <<: *image
  depends_on: [router_h2]
  networks: [h2]
  volumes: [hanging-var:/app/var]
  environment:
    HANGING_ZENOH_MODE: client
    HANGING_ZENOH_CONNECT: tcp/router_h2:7447
    HANGING_ROBOT: sim_0

services:
  router_h1:
    <<: *image
    command: [hanging-router, --listen, "tcp/0.0.0.0:7447"]
    networks: [h1, link]
  router_h2:
    <<: *image
    command: [hanging-router, --listen, "tcp/0.0.0.0:7447", --connect, "tcp/router_h1:7447"]
    depends_on: [router_h1]
    networks: [h2, link]
  sim:
    <<: *on_h1
    command: [hanging-sim]
  perception:
    <<: *on_h1
    command: [hanging-perception]
  reasoning:
    <<: *on_h2
    command: [hanging-reasoning]
  part_learning:
    <<: *on_h2
    command: [hanging-part-learning]
  pose_solver:
    <<: *on_h2
    command: [hanging-pose-solver]

networks:
  h1: {}
  h2: {}
  link: {}

volumes:
  hanging-var: {}
