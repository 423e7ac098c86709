# @package _global_
# qrlab's extension over the paper's grid: the λ-jac-QRnet and u-jac-QRnet models with the
# settings of paper_satellite, their records beside its own (one aggregation reads both):
#   python -m src.run -m experiment=jac_satellite
defaults:
  - paper_satellite
hydra:
  sweeper:
    params:
      arch: lambda_jac_qrnet,u_jac_qrnet
