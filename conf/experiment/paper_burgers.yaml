# @package _global_
# The paper's protocol on Burgers (docs/protocol.md §2-5):
#   python -m src.run -m experiment=paper_burgers                 # the trained models
#   python -m src.run -m experiment=paper_burgers arch=lqr seed=0 # LQR, once per size
# The lists below are Hydra's sweep: a list on the command line replaces its own (e.g.
# `seed=0,1`). Every trial leaves a record in experiments/burgers/trials, which later runs
# (and `dvc repro`) skip. dvc.yaml tracks this file as the protocol's parameters.
defaults:
  - override /problem: burgers
train:
  max_iter: 30000         # a safety cap only: training stops on the loss rule (protocol §3)
  dtype: float32          # training precision; models are evaluated in float64
eval:
  test_seed: 0
  test_ntraj: 400         # one test set for every trial
  mc_seed: 0
  mc_count: 100           # Monte Carlo initial conditions at ‖x0 - x_f‖ = mc_radius
  mc_radius: 1.2
paths:
  records_dir: experiments/burgers/trials
  models_dir: experiments/burgers/models   # the trained controllers, shipped beside their records
progress: false
require_clean_tree: true   # records from committed code only (=false: a development run)
hydra:
  sweeper:
    params:
      # sizes outermost and the value models first: the longest trials start first
      ntraj: 128,64,32,16,8
      arch: v_nn,qrnet,sqrnet,lambda_nn,lambda_qrnet,u_nn,u_qrnet
      seed: 0,1,2,3,4,5,6,7,8,9
