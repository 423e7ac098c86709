# @package _global_
# Beyond the paper's tests: a certified ellipsoid around x_f (src/evaluation/certificate.py)
# for the Burgers protocol's QRnet-type models, by the inner-ellipsoid argument alone (64
# states: no branch and bound), reusing the protocol's models:
#   python -m src.run -m experiment=certificate_burgers
# The release's shipped controllers are certified without the data sets by
#   python -m src.trial.certify burgers --set check_count=200 lyapunov=closed_loop
defaults:
  - paper_burgers
  - /eval/certificate@eval.certificate: lyapunov   # conf/eval/certificate/lyapunov.yaml
eval:
  certificate:
    lyapunov: closed_loop # P of A_clᵀP + PA_cl = -I: a larger certified ball than LQR's P
    check_count: 200      # simulations inside the certified set (64 states: ten times dearer)
tracking:
  experiment: qrlab-certificate
paths:
  records_dir: experiments/burgers/certificate/records
hydra:
  sweeper:
    params:
      ntraj: 8,16,32,64,128
      arch: lambda_qrnet,u_qrnet,lambda_jac_qrnet,u_jac_qrnet
      seed: 0,1,2
