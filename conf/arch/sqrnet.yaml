# Value model (protocol §3): V̂ → ∇V̂ → u*(x; ∇V̂).
name: sqrnet
hidden_layers: 5
neurons: 32
value_weight: 0.2         # protocol §3 (Burgers)
costate_weight: 0.0
gamma: 1.0               # initial γ of log(1 + γ V_LQR)/γ (trainable)
