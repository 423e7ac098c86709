# Value model (protocol §3): V̂ → ∇V̂ → u*(x; ∇V̂).
name: v_nn
hidden_layers: 5
neurons: 32
value_weight: 0.2         # protocol §3 (Burgers)
costate_weight: 0.0
