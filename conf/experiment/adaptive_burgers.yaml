# @package _global_
# Adaptive data against the fixed draw on Burgers (issue 35; docs/sampling.md): the paper's
# training and tests, each model's training set grown in rounds by a sampler (conf/sampling/)
#   python -m src.run -m experiment=adaptive_burgers
#   python -m src.analysis.adaptive burgers        # the strategies table and figures
# Budgets 16 and 32 share their rounds (32 goes on from 16's), so the smaller runs first.
defaults:
  - paper_burgers
  - override /sampling: failures
tracking:
  experiment: qrlab-adaptive     # an MLflow experiment of its own, apart from the protocol
paths:
  records_dir: experiments/burgers/adaptive/trials
  models_dir: experiments/burgers/adaptive/models
hydra:
  sweeper:
    params:
      ntraj: 16,32
      sampling: failures,uniform
      arch: v_nn,u_nn,lambda_qrnet,u_qrnet
      seed: 0,1,2,3,4,5,6,7,8,9
