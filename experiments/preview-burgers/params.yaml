problem: burgers
n_jobs: 2
sweep:
  archs: v_nn,qrnet,sqrnet,lambda_nn,lambda_qrnet,u_nn,u_qrnet
  sizes: 8,16
  seeds: 0,1
  max_iter: 2000
eval:
  test_seed: 0
  test_ntraj: 400
  mc_seed: 0
  mc_count: 100
  mc_radius: 1.2
