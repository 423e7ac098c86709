# @package _global_
# The paper's protocol on the authors' satellite example (src/problems/satellite.py), qrlab's
# third problem, sized to fit a sitting on two cores:
#   python -m src.run -m experiment=paper_satellite
#   python -m src.run -m experiment=paper_satellite arch=lqr seed=0
defaults:
  - override /problem: satellite
train:
  max_iter: 30000         # a safety cap only: training stops on the loss rule (protocol §3)
  dtype: float32
eval:
  test_seed: 0
  test_ntraj: 50
  mc_seed: 0
  mc_count: 20
  mc_radius: 0.9          # the authors' dist rule: a 128° rotation at rest (at 1 and above,
                          # a half turn plus rates)
  simulation:
    t_final: 300.0        # the slowest LQR modes decay as e^{-0.065 t}: from 0.9, 140 s
paths:
  records_dir: experiments/satellite/trials
  models_dir: experiments/satellite/models   # the trained controllers, shipped beside their records
progress: false
require_clean_tree: true   # records from committed code only (=false: a development run)
hydra:
  sweeper:
    params:
      ntraj: 32,16,8
      arch: v_nn,qrnet,sqrnet,lambda_nn,lambda_qrnet,u_nn,u_qrnet
      seed: 0,1,2
