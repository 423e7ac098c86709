# The evaluation sets and the closed-loop simulation of protocol §2 and 4.
test_ntraj: 400         # one independent test set (seed below), the same for every trial
test_seed: 0
mc_count: 100           # the Monte Carlo initial conditions at ‖x0 - x_f‖ = mc_radius
mc_radius: 1.2
mc_seed: 0
simulation:
  t_final: 150.0        # stop at t = 150 …
  f_tol: 1.0e-5         # … or once ‖f(x, û(x))‖₂ < f_tol
  divergence_norm: 100.0
  rtol: 1.0e-5          # integrator tolerances: the convergence study of docs/closed-loop-tests.md
  atol: 1.0e-7
  loose_after: 60.0     # a trajectory not settled by t = 60 goes on to t_final at
  loose_rtol: 1.0e-4    # these (its verdict and its NaN cost do not need the last digits)
  loose_atol: 1.0e-6
  max_steps: 100000
# The closed-loop tests beyond the protocol's (src/evaluation/registry.py) are off: a test
# runs where eval.<name> is set, e.g. +eval/robustness=margins
# (conf/eval/robustness/), as experiment=robustness_<problem> does.
