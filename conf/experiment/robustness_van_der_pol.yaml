# @package _global_
# Beyond the paper's tests: each model's margins (src/evaluation/robustness.py) to delay,
# sampling, measurement noise and model error, on the Van der Pol protocol's models (trained
# once: the model key leaves the evaluation out, so these trials reuse the protocol's models):
#   python -m src.run -m experiment=robustness_van_der_pol
#   python -m src.run -m experiment=robustness_van_der_pol arch=lqr seed=0
#   python -m src.analysis problem=van_der_pol out_dir=experiments/van_der_pol/robustness \
#       tracking.experiment=qrlab-robustness
defaults:
  - paper_van_der_pol
  - /eval/robustness@eval.robustness: margins   # conf/eval/robustness/margins.yaml
eval:
  robustness:
    escape: null          # the oscillator swings out to 3.8× and back: the simulation's ball
tracking:
  experiment: qrlab-robustness   # an MLflow experiment of its own, apart from the protocol
paths:
  records_dir: experiments/van_der_pol/robustness/trials
hydra:
  sweeper:
    params:
      ntraj: 32,8
      arch: u_nn,qrnet,lambda_qrnet,u_qrnet
      seed: 0,1,2
