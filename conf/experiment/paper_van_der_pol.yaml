# @package _global_
# The same protocol on Van der Pol (docs/protocol.md §1.2), qrlab's second problem:
#   python -m src.run -m experiment=paper_van_der_pol
#   python -m src.run -m experiment=paper_van_der_pol arch=lqr seed=0
defaults:
  - override /problem: van_der_pol
train:
  max_iter: 30000         # a safety cap only: training stops on the loss rule (protocol §3)
  dtype: float32
eval:
  test_seed: 0
  test_ntraj: 100
  mc_seed: 0
  mc_count: 20
  mc_radius: 1.2
paths:
  records_dir: experiments/van_der_pol/trials
  models_dir: experiments/van_der_pol/models   # the trained controllers, shipped beside their records
progress: false
require_clean_tree: true   # records from committed code only (=false: a development run)
hydra:
  sweeper:
    params:
      ntraj: 32,16,8
      arch: v_nn,qrnet,sqrnet,lambda_nn,lambda_qrnet,u_nn,u_qrnet
      seed: 0,1,2,3,4,5,6,7,8,9
