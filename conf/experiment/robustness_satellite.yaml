# @package _global_
# Beyond the paper's tests: each model's margins (src/evaluation/robustness.py) to delay,
# sampling, measurement noise and actuator gain, on the satellite protocol's models (trained
# once: the model key leaves the evaluation out, so these trials reuse the protocol's models):
#   python -m src.run -m experiment=robustness_satellite
#   python -m src.run -m experiment=robustness_satellite arch=lqr seed=0
#   python -m src.analysis problem=satellite out_dir=experiments/satellite/robustness \
#       tracking.experiment=qrlab-robustness
# The satellite's dynamics have no float parameter (its inertia is a matrix; scaling it as a
# whole only scales the torques by its inverse, which the actuator gain margin covers), so its
# model error is the actuator gain. Its time scale is slow (the slowest LQR mode decays as
# e^{-0.065 t}): the sampling period and the searches' ends are ten times Burgers'.
defaults:
  - paper_satellite
  - /eval/robustness@eval.robustness: margins   # conf/eval/robustness/margins.yaml
eval:
  robustness:
    period: 0.5           # the nominal sampling period h (delay and noise at this h)
    max_delay: 20.0       # the upper ends of the searches
    max_period: 20.0
    t_final: 300.0        # as the Monte Carlo test's
tracking:
  experiment: qrlab-robustness   # an MLflow experiment of its own, apart from the protocol
paths:
  records_dir: experiments/satellite/robustness/trials
hydra:
  sweeper:
    params:
      ntraj: 32,8
      arch: u_nn,qrnet,lambda_qrnet,u_qrnet
      seed: 0               # one seed: the margins of the satellite cost minutes per model
