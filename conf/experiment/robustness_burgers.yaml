# @package _global_
# Beyond the paper's tests: each model's margins (src/evaluation/robustness.py) to delay,
# sampling, measurement noise and model error, on the Burgers protocol's models (trained
# once: the model key leaves the evaluation out, so these trials reuse the protocol's models):
#   python -m src.run -m experiment=robustness_burgers
#   python -m src.run -m experiment=robustness_burgers arch=lqr seed=0
#   python -m src.analysis problem=burgers out_dir=experiments/burgers/robustness \
#       tracking.experiment=qrlab-robustness
defaults:
  - paper_burgers
eval:
  robustness:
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
    escape: 2.0           # a loop that takes the state 2× as far as it started has failed
    threshold: 1.0e-3
    rtol: 1.0e-4          # the integrator's tolerances in these simulations
    atol: 1.0e-6
tracking:
  experiment: qrlab-robustness   # an MLflow experiment of its own, apart from the protocol
paths:
  records_dir: experiments/burgers/robustness/trials
hydra:
  sweeper:
    params:
      ntraj: 128,8
      arch: u_nn,qrnet,lambda_qrnet,u_qrnet
      seed: 0,1,2
