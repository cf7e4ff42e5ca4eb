# Overlay for compose.yml: the same topology on a secured bus (mutual TLS + access control).
#   tools/make_certs.sh var/certs router        # once; "router" = the name clients dial
#   docker compose -f deploy/compose.yml -f deploy/compose.secure.yml up
# Certificates are bind-mounted read-only from var/certs (never baked into the image).
# See deploy/SECURITY.md.
x-certs: &certs ../var/certs:/app/var/certs:ro

services:
  router:
    command: [hanging-router, --zenoh-config, deploy/zenoh/secure-router.json5,
              --listen, "tls/0.0.0.0:7447"]
    volumes: [*certs]
  sim:
    environment:
      HANGING_ZENOH_CONFIG: deploy/zenoh/secure-client-sim.json5
      HANGING_ZENOH_CONNECT: tls/router:7447
    volumes: [*certs]
  perception:
    environment:
      HANGING_ZENOH_CONFIG: deploy/zenoh/secure-client-perception.json5
      HANGING_ZENOH_CONNECT: tls/router:7447
    volumes: [*certs]
  reasoning:
    environment:
      HANGING_ZENOH_CONFIG: deploy/zenoh/secure-client-reasoning.json5
      HANGING_ZENOH_CONNECT: tls/router:7447
    volumes: [*certs]
  part_learning:
    environment:
      HANGING_ZENOH_CONFIG: deploy/zenoh/secure-client-part_learning.json5
      HANGING_ZENOH_CONNECT: tls/router:7447
    volumes: [*certs]
  pose_solver:
    environment:
      HANGING_ZENOH_CONFIG: deploy/zenoh/secure-client-pose_solver.json5
      HANGING_ZENOH_CONNECT: tls/router:7447
    volumes: [*certs]
