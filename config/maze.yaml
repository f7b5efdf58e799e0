# 2D maze world (paper Sec. V, Table I right): static and moving circles between a random start
# and goal. Units: px, world steps. Read by hipbi-bench and by the controller / planner /
# sim_bridge nodes (--params-file). Same structure as box.yaml.
/**:
  ros__parameters:
    scenario: maze
    seed: 0
    world:
      size: 1000.0          # side of the square holding start and goal [px]
      obstacles: 20         # number m of circles
      radius: [25.0, 45.0]  # circle radius range [px]
      moving_fraction: 0.5  # share of moving circles
      speed: [1.0, 3.0]     # speed range of the moving circles [px/step]
      min_separation: 600.0 # minimum start-goal distance [px]
      clearance: 80.0       # free radius around start and goal [px]
      goal_tolerance: 15.0  # success radius [px]
      max_steps: 500
    model:
      a_max: 6.0            # [px/step^2]
      v_max: 10.0           # [px/step]
      radius: 5.0           # particle radius [px]
    experts:
      names: [goal, spheres, damping, curl_ccw, curl_cw]
      goal: {type: goal, gain: 3.0, damping: 0.35, softness: 0.025, w_far: 1.0, w_near: 5.0, sigma: 40.0}
      # max_damping: cap on the damping term's rate [1/step] (core/experts/distance.py);
      # 0 = none. At one step per period the uncapped rate (up to 10 x damping = 20)
      # made the particle bounce between two close circles. 0.5: RMPflow safety
      # 76 -> 87% on held-out seeds 100-199 (README "Maze safety"). brake: 0 = off.
      spheres: {type: spheres, weight: 200.0, r_w: 60.0, gain: 4.0, length: 15.0, damping: 2.0, sigma_v: 2.0, brake: 0.0, max_damping: 0.5}
      damping: {type: damping, gain: 0.05, weight: 0.1}
      curl_ccw: {type: curl, sign: 1.0, gain: 3.0, softness: 0.025, weight: 1.0}
      curl_cw: {type: curl, sign: -1.0, gain: 3.0, softness: 0.025, weight: 1.0}
    rmpflow:
      weights: [1.0, 1.0, 1.0, 1.0, 1.0]
    cost:
      goal_weight: 0.01       # per px of mean goal distance
      terminal_weight: 0.01   # per px of final goal distance
      collision_weight: 1000.0  # per fraction of the horizon in collision
      margin: 10.0            # clearance below which a planned step counts as collision [px]
      lambda_pi: 0.0          # paper: 0
    hipbi:
      horizon: 75
      dt: 1.0
      segments: 1
      alpha_scale: 1.0
      s_min: 2.0
      s_max: 200.0
      warm_precision: 8.0     # precision cap at each warm start: keeps re-exploring
      prior_mix: 0.5          # share of the uniform prior mixed into each warm start
      execute: best
      beta_floor: 0.05        # least temperature of any expert (never switched off)
      replan_every: 5         # world steps between plans (controller runs every step)
      icem: {population: 64, elites: 8, iterations: 3, population_decay: 1.25, keep_elites: 0.3, momentum: 0.1}
    icem_mpc:
      horizon: 75
      dt: 1.0
      std_init: 0.5
      noise_exponent: 2.0
      icem: {population: 64, elites: 8, iterations: 3, population_decay: 1.25, keep_elites: 0.3, momentum: 0.1}
    latency:
      mode: work                       # work (deterministic) | wallclock (measured)
      sample_steps_per_world_step: 2000  # planner throughput the world is calibrated to
