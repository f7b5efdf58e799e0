# Franka Panda in PyBullet (paper Sec. V, "Manipulation Environment"), dynamic setting:
# 1 to 5 spheres (world.n_obstacles) moving at constant velocity, bouncing along the path between the boxes.
# Units: m, s, rad. Read by hipbi-bench (--env panda_dynamic) and by the controller, planner
# and sim_bridge nodes (--params-file). Official Panda limits are enforced by the model.
/**:
  ros__parameters:
    scenario: panda_dynamic
    seed: 0
    world:
      setting: dynamic
      n_obstacles: 5        # the bridge's episode; hipbi-bench sweeps --obstacles
      max_time: 20.0          # episode length [s]
      goal_tolerance: 0.05    # target radius [m]
      # Spheres on the arm's way between the targets (sim_bridge/panda_scene.py): the arc of
      # the hand around the base between neighbouring boxes, the straight cut past the base
      # column between opposite ones; crowded into a wall on one stretch of it.
      path: hand              # hand | segment
      arc_radius: 0.54        # the hand's arc around the base [m]
      path_fraction: [0.3, 0.7]   # stretch of the way from the intermediate target
      cluster: 0.08           # half width of the wall's stretch (fraction of the way); 0 = spread
      lateral: 0.12           # horizontal offset across the way [m]
      path_height: [0.2, 0.42]    # sphere centre height [m] (targets at 0.32)
      sphere_radius: [0.04, 0.07] # [m]
      axis_clearance: 0.15    # gap to the base's vertical axis [m]
      target_clearance: 0.12  # gap to either target [m]
      speed: [0.05, 0.2]      # [m/s]
      travel: 0.15            # half length of each sphere's bounce across the way [m]
      floor_height: 0.0       # table top [m] (floor expert, cost)
    model:
      margin: 0.0             # share of the official limits kept in reserve
    experts:
      names: [goal, spheres, boxes, floor, self_collision, joint_limits, velocity_limits, damping]
      goal: {gain: 3.0, damping: 4.0, softness: 8.0, w_far: 1.0, w_near: 5.0, sigma: 0.1}
      # brake: the spheres' push is at least brake x the deceleration that stops the
      # approach within the clearance (sdot^2 / 2 s; core/experts/distance.py); 0 = off.
      # 4: spheres at 0.2-0.4 m/s, seeds 50-149: safety 93 -> 100% (RMPflow), 90 -> 99%
      # (HiPBI); README "Fast spheres".
      spheres: {weight: 2.0, r_w: 0.2, gain: 6.0, length: 0.04, damping: 4.0, sigma_v: 0.05, gate_eps: 0.05, brake: 4.0}
      boxes: {weight: 2.0, r_w: 0.15, gain: 6.0, length: 0.04, damping: 4.0, sigma_v: 0.05, gate_eps: 0.05}
      damping: {gain: 2.0, weight: 0.05}
    rmpflow:
      weights: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
    cost:
      goal_weight: 1.0        # per m of mean end-effector goal distance
      terminal_weight: 2.0    # per m of final goal distance
      collision_weight: 100.0 # per fraction of the look-ahead in collision
      margin: 0.02            # planned clearance below which a step counts as collision [m]
                              # (moving spheres: 0.01 let 4 of 250 episodes touch a sphere
                              # on seeds 0-49, 0.02 none; panda_static keeps 0.01)
      margin_growth: 1.0      # a moving sphere's uncertainty band beyond margin grows by
                              # this times the distance it moves along the forecast
                              # (|v| t); a step in the band counts partly (rollout.py)
      margin_growth_cap: 0.05 # widest band [m]: the constant-velocity forecast misses the
                              # spheres' bounces (the planner is not told where they are)
      self_margin: 0.01       # planned self-collision sphere clearance below which a step
                              # counts as collision [m] (PyBullet saw a link2-hand contact
                              # at a sphere clearance of 5 mm)
      lambda_pi: 0.0          # paper: 0
    hipbi:
      horizon: 25             # look-ahead steps (paper: 25 = 2.5 s at 10 Hz)
      dt: 0.1                 # look-ahead step [s]
      substeps: 2
      segments: 1
      alpha_scale: 2.0
      s_min: 2.0
      s_max: 200.0
      warm_precision: 8.0
      prior_mix: 0.5
      beta_floor: 0.05
      execute: best
      icem: {population: 32, elites: 6, iterations: 3, population_decay: 1.25, keep_elites: 0.3, momentum: 0.1}
    icem_mpc:
      horizon: 25
      dt: 0.1
      icem: {population: 32, elites: 6, iterations: 3}
    bench:
      plan_hz: 10.0           # planning rate of the asynchronous HiPBI episodes [Hz]
      control_hz: 100.0       # control and simulation rate of the episodes [Hz]
    sim:
      rate: 100.0             # bridge physics / control period [Hz]
    controller:
      rate: 200.0             # controller tick [Hz]
    planner:
      rate: 10.0              # live planning rate [Hz], the paper's (~40 ms per cycle at
                              # population 32 on the compiled path, see README "Speed");
                              # the benchmarks plan at bench.plan_hz in simulated time
