# LQR: u = u_f - K e (no training).
name: lqr
