# Radau collocation of the OCP solved by IPOPT (CasADi); costates from the multipliers.
method: direct
intervals: 60
degree: 3
horizon: 60.0
first_interval: 1.0     # the first mesh interval is first_interval / intervals
steady_tol: 1.0e-5
cut_tol: 1.0e-5
