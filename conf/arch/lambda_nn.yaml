# Costate model (protocol §3): λ̂ → u*(x; λ̂).
name: lambda_nn
hidden_layers: 5
neurons: 32
costate_weight: 0.0       # loss_λ weight; 0 for Burgers (protocol §3)
