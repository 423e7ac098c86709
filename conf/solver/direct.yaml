# Radau collocation of the OCP solved by IPOPT (CasADi); costates from the multipliers.
method: direct
intervals: 40
degree: 3
horizon_direct: 60.0
first_interval: 0.4     # the first mesh interval is first_interval / intervals
steady_tol: 1.0e-5
cut_tol: 1.0e-5
