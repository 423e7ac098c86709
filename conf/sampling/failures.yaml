# Adaptive data where the closed loop fails (src/sampling/failures.py): rounds of
# train → probe → solve → retrain from the fixed set's first `initial` trajectories.
#   python -m src.run sampling=failures arch=u_nn ntraj=32
name: failures
initial: 8        # round 0: the fixed training set's first 8 trajectories
per_round: 4      # BVPs solved per round (ntraj = initial + k·per_round)
probes: 64        # closed-loop simulations per round from fresh initial conditions …
radius: 1.2       # … at ‖x0 - x_f‖ = radius (the Monte Carlo test's; another random stream)
escapes: 2        # of the per_round BVPs, this many start on the escape paths of the worst
                  # probes that stalled inside the ball, the rest where the worst began
