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
