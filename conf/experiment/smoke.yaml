# @package _global_
# A one-minute sweep that exercises the whole pipeline (data, training, the closed-loop tests,
# the MLflow runs) on Van der Pol with small sets, to check an installation:
#   python -m src.run -m experiment=smoke
# Its results mean nothing; its data sets and models stay in the cache, so a rerun skips all.
defaults:
  - override /problem: van_der_pol
train:
  max_iter: 100
eval:
  test_ntraj: 8
  mc_count: 8
hydra:
  sweeper:
    params:
      arch: lqr,u_qrnet
      ntraj: 4
      seed: 0
