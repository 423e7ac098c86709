# @package _global_
# Beyond the paper's tests: each model's margins (src/evaluation/robustness.py) to delay,
# sampling, measurement noise and model error, on the Burgers protocol's models (trained
# once: the model key leaves the evaluation out, so these trials reuse the protocol's models):
#   python -m src.run -m experiment=robustness_burgers
#   python -m src.run -m experiment=robustness_burgers arch=lqr seed=0
#   python -m src.analysis problem=burgers out_dir=experiments/burgers/robustness \
#       tracking.experiment=qrlab-robustness
defaults:
  - paper_burgers
  - /eval/robustness@eval.robustness: margins   # conf/eval/robustness/margins.yaml
eval:
  robustness:
    escape: 2.0           # a loop that takes the state 2× as far as it started has failed
tracking:
  experiment: qrlab-robustness   # an MLflow experiment of its own, apart from the protocol
paths:
  records_dir: experiments/burgers/robustness/trials
hydra:
  sweeper:
    params:
      ntraj: 128,8
      arch: u_nn,qrnet,lambda_qrnet,u_qrnet
      seed: 0,1,2
