# Control model (protocol §3): û = σ(...) directly.
name: u_qrnet
hidden_layers: 5
neurons: 32
