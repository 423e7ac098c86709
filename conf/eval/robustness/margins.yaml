# The robustness margins of src/evaluation/robustness.py (RobustnessTest): off in the
# paper's protocol (conf/eval/paper.yaml), on in experiment=robustness_<problem>, or in any
# run with +eval/robustness=margins. A problem's experiment sets what differs for it.
count: 20             # the Monte Carlo initial conditions the margins are found on
period: 0.05          # the nominal sampling period h (delay and noise at this h)
max_delay: 2.0        # the upper ends of the searches
max_period: 2.0
max_noise: 0.5
noise_ball: 0.1       # noisy loop "stable": ultimately within this ball
noise_seed: 0
max_deviation: 1.0    # relative parameter deviation (downwards at most 0.99)
parameters: null      # null: the float parameters of the dynamics, and input_gain
tolerance: 0.05       # bisections stop at a bracket 5 % of its lower end
t_final: 40.0
escape: null          # null: the simulation's divergence ball; else that many times ‖x0 - x_f‖
threshold: 1.0e-3
rtol: 1.0e-4          # the integrator's tolerances in these simulations
atol: 1.0e-6
