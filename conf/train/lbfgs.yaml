# Full-batch L-BFGS (scipy L-BFGS-B on torch float64 losses), protocol §3.
max_iter: 2000
ftol: 2.220446049250313e-09   # scipy's default: relative loss change
gtol: 1.0e-12                # keeps the projected-gradient test out of the way
history: 10
threads: 1
progress: true
