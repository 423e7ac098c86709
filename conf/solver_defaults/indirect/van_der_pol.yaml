# What Van der Pol changes in conf/solver/indirect.yaml: its saturated control needs the finer
# mesh for the quadrature check (protocol §2), and its trajectories settle sooner.
tol: 1.0e-5
horizon_initial: 20.0
horizon_max: 120.0
