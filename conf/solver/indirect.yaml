# The paper's method: the Pontryagin BVP by Lobatto IIIA collocation (SPEC 2).
method: indirect
backend: riccati        # riccati: structured Newton + Riccati sweep; scipy: solve_bvp
tol: null               # null: the problem's residual_tol (1e-4 Burgers, 1e-5 Van der Pol)
max_nodes: 1500
horizon_initial: null   # null: the problem's (30 Burgers, 20 Van der Pol)
horizon_max: null       # null: the problem's (150 Burgers, 120 Van der Pol)
horizon_factor: 1.2
steady_tol: 1.0e-5
cut_tol: 1.0e-5
warm_start_rtol: 1.0e-4
initial_layer_step: null  # null: the problem's (1e-6 Burgers: damps stiff modes; none VdP)
initial_layer_growth: 1.5
