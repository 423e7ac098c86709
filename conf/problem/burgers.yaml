# The unstable Burgers'-type PDE of the paper (protocol §1.1). Keys are Burgers' constructor arguments.
name: burgers
n_states: 64
nu: 0.02
beta: 0.1
n_modes: 10
source_amplitude: 25.0   # α(ξ) = source_amplitude·|(ξ + 1/5)(ξ - 1/5)| on |ξ| ≤ 1/5 (the paper's 25)
