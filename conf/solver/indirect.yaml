# The paper's method: the Pontryagin BVP by Lobatto IIIA collocation (protocol §2).
# Generic values; a problem's own are in conf/solver_defaults/indirect/<problem>.yaml.
method: indirect
backend: riccati        # riccati: structured Newton + Riccati sweep; scipy: solve_bvp
tol: 1.0e-4             # relative collocation residual per mesh interval
max_nodes: 1500
horizon_initial: 30.0   # horizon continuation: T = 30, ×horizon_factor while not steady …
horizon_max: 150.0      # … up to 150
horizon_factor: 1.2
steady_tol: 1.0e-5      # L and ‖f‖₂ at T below which the horizon is long enough
cut_tol: 1.0e-5         # samples kept up to the first point with L below this
warm_start_rtol: 1.0e-4
initial_layer_step: 0.0 # first step of the geometric mesh layer at t = 0 (0: none)
initial_layer_growth: 1.5
