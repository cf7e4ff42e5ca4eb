# The service graph `hang up` runs: one OS process per service instance, all connected to the
# embedded Zenoh router. Wiring is data: services find each other by key expression only.
robot: sim_0
router:
  listen: tcp/127.0.0.1:7447
services:
  sim:
    module: services.sim.main
  perception:
    module: services.perception.main
  reasoning:
    module: services.reasoning.main
  part_learning:
    module: services.part_learning.main
  pose_solver:
    module: services.pose_solver.main
# Several machines: `hang up --host h1` on the robot's computer, `hang up --host h2` on the
# other (`hang demo --host h2` runs the demo from there). Each host runs its own router; its
# services connect to it on loopback as clients, and the routers link over the network (h2
# connects to h1), so every sample between hosts goes router to router. Put the machines' own
# addresses here. Models and exemplars are files: perception (h1) loads the model that part
# learning (h2) announces by path, so var/ must be storage both hosts see (compose: a shared
# volume). deploy/compose.hosts.yml is this topology in containers; tests/faults/
# test_multihost_demo.py runs it in two network namespaces and cuts the link.
hosts:
  h1:
    services: [sim, perception]
    listen: [tcp/127.0.0.1:7447, tcp/192.168.1.10:7448]
  h2:
    services: [reasoning, part_learning, pose_solver]
    listen: [tcp/127.0.0.1:7447]
    connect: [tcp/192.168.1.10:7448]
