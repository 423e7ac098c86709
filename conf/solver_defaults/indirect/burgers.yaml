# What Burgers changes in conf/solver/indirect.yaml: νD2 makes the closed loop stiff
# (eigenvalues down to about -1.7e4), and the collocation does not damp stiff modes; a mesh
# layer at t = 0 does (src.data.collocation.initial_layer).
initial_layer_step: 1.0e-6
