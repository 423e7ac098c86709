# What the satellite changes in conf/solver/indirect.yaml: its slow attitude dynamics (the
# LQR's slowest modes decay as e^{-0.065 t}) need the authors' horizons, 60 and up to 300.
horizon_initial: 60.0
horizon_max: 300.0
