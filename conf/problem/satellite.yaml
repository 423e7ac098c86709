# Rigid satellite attitude control with saturated torques (the authors' satellite example).
# Keys are Satellite's constructor arguments.
name: satellite
inertia: [[59.22, -1.14, -0.8], [-1.14, 40.56, 0.1], [-0.8, 0.1, 57.6]]
u_max: 0.3
w_q: 1.0
w_omega: 1.0
w_u: 1.0
max_rate_deg: 5.0
