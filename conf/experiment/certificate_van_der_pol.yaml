# @package _global_
# Beyond the paper's tests: a certified region of attraction (src/evaluation/certificate.py)
# for the Van der Pol protocol's QRnet-type models (the model key leaves the evaluation out,
# so these trials reuse the protocol's models):
#   python -m src.run -m experiment=certificate_van_der_pol
# The release's shipped controllers are certified without the data sets by
#   python -m src.trial.certify van_der_pol --set check_count=2000 roa_grid=41
defaults:
  - paper_van_der_pol
  - /eval/certificate@eval.certificate: lyapunov   # conf/eval/certificate/lyapunov.yaml
eval:
  certificate:
    roa_grid: 41          # the empirical region of attraction on a 41 × 41 grid of the box
tracking:
  experiment: qrlab-certificate   # an MLflow experiment of its own, apart from the protocol
paths:
  records_dir: experiments/van_der_pol/certificate/records
hydra:
  sweeper:
    params:
      ntraj: 32
      arch: lambda_qrnet,u_qrnet,lambda_jac_qrnet,u_jac_qrnet
      seed: 0,1,2,3,4,5,6,7,8,9
