# What Van der Pol changes in conf/solver/direct.yaml: its saturated control needs a finer mesh
# for the Hamiltonian check. On the test set's first 20 initial conditions 60 intervals pass 2
# of 5, 240 pass 16 of 20, 360 pass 20 of 20 with V(x0) within 5.3e-8 of the indirect solver's
# (tests/test_bvp.py). Burgers passes at the default 60; the satellite has no direct method.
intervals: 360
