# The certified region of attraction of src/evaluation/certificate.py (CertificateTest): off in
# the paper's protocol, on in experiment=certificate_<problem> or in any run with
# +eval/certificate=lyapunov. W = eᵀPe; its largest sublevel set proven to be a region of
# attraction by interval/affine bounds of the closed loop (src/certification).
lyapunov: auto          # P: lqr, closed_loop (the model's own linearisation), auto (lqr where it is one)
level_max: null         # null: the largest W over the initial-condition distribution and the Monte Carlo set
branch_max_states: 3    # branch and bound beyond the inner box on problems this small
resolution: 1.0e-3      # its finest box, relative to the distance from x_f
max_boxes: 2000000
check_count: 2000       # initial conditions simulated inside the certified set: all must converge
check_seed: 0
roa_grid: 0             # two-state problems: the empirical region of attraction on a grid this side
