# 2D box world (paper Sec. V, Table I left). Units: px, world steps.
# Read by hipbi-bench and by the controller / planner / sim_bridge nodes (--params-file).
/**:
  ros__parameters:
    scenario: box
    seed: 0
    world:
      speed: 5.0            # box speed [px/step]
      travel: 100.0         # half range of the box's horizontal travel [px]
      half_size: 160.0      # outer half size of the box [px]
      wall: 20.0            # wall thickness [px]
      goal_tolerance: 15.0  # success radius [px]
      max_steps: 500
    model:
      a_max: 6.0            # [px/step^2]
      v_max: 10.0           # [px/step]
      radius: 5.0           # particle radius [px]
    experts:
      names: [goal, boxes, damping, curl_ccw, curl_cw]
      goal: {type: goal, gain: 3.0, damping: 0.35, softness: 0.025, w_far: 1.0, w_near: 5.0, sigma: 40.0}
      # max_damping (cap on the damping term's rate, 0 = none) stays 0 here: 0.5 let HiPBI
      # at LA 25 touch the box in every episode (README "Maze safety"). brake: 0 = off.
      boxes: {type: boxes, weight: 200.0, r_w: 60.0, gain: 4.0, length: 15.0, damping: 2.0, sigma_v: 2.0, brake: 0.0, max_damping: 0.0}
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
      margin_growth: 1.0      # the moving box's uncertainty band beyond margin grows by
                              # this times the distance it moves along the forecast
      margin_growth_cap: 10.0 # widest band [px]: the constant-velocity forecast misses
                              # the box reversing at the end of its travel (live stack,
                              # box seed 0: 4 of 60 runs collided without it, 0 of 60
                              # with it; README "Known gaps")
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
