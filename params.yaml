# The protocol of `dvc repro`, one entry per problem (protocol §2–5; dvc.yaml's stages run for
# each): change a value here and dvc reruns only what depends on it; the sweep itself skips
# every trial that already has a record (experiments/<problem>/trials) or a finished run.
problems:
  burgers:                  # the paper's protocol
    n_jobs: 2               # BVP workers of the data stages
    sweep:
      archs: v_nn,qrnet,sqrnet,lambda_nn,lambda_qrnet,u_nn,u_qrnet   # protocol §3; LQR: seed 0 only
      sizes: 128,64,32,16,8   # training trajectories, largest first (the longest trials start first)
      seeds: 0,1,2,3,4,5,6,7,8,9   # ten trials per size
      max_iter: 2000          # L-BFGS iteration cap
      dtype: float64          # training precision (float32 | float64); models are evaluated in float64
    eval:
      test_seed: 0
      test_ntraj: 400
      mc_seed: 0
      mc_count: 100
      mc_radius: 1.2
  van_der_pol:              # qrlab's second problem (protocol §1.2), the same pipeline
    n_jobs: 2
    sweep:
      archs: v_nn,qrnet,sqrnet,lambda_nn,lambda_qrnet,u_nn,u_qrnet
      sizes: 32,16,8
      seeds: 0,1,2,3,4,5,6,7,8,9
      max_iter: 2000
      dtype: float64
    eval:
      test_seed: 0
      test_ntraj: 100
      mc_seed: 0
      mc_count: 20
      mc_radius: 1.2
