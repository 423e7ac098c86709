# Full-batch L-BFGS (scipy L-BFGS-B on torch losses), protocol §3.
max_iter: 30000            # a safety cap only: training stops on the loss rule, ftol (protocol §3)
dtype: float32             # training precision (float32 | float64; the panel that chose it:
                           # experiments/burgers/precision/README.md); models are always evaluated in float64
ftol: 2.220446049250313e-09   # scipy's default: relative loss change
gtol: 1.0e-12                # keeps the projected-gradient test out of the way
history: 10
device: cpu                # where the loss and its gradient run: cpu | cuda | cuda:<n> (part of the model key)
