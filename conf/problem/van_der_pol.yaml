# Van der Pol with a saturated control (protocol §1.2).
name: van_der_pol
mu: 2.0
b: 1.5
u_max: 1.0
x_bounds: [3.0, 4.0]
