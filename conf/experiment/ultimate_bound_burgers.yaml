# @package _global_
# Section 5 on Burgers (src/analysis/section5/__main__.py), as experiments/burgers/ultimate_bound/
# holds it, and as dvc's ultimate_bound@burgers stage runs it:
#   python -m src.analysis.section5 experiment=ultimate_bound_burgers
# Every model of release 1 (experiments/burgers/trials, each with its shipped model file in
# experiments/burgers/models: a model is paired only with the record that judged it); the
# search against sampling for u-QRnet and V-NN at 8 and 128 trajectories, seed 0.
defaults:
  - paper_burgers
search:
  budget: 20
  sizes: [8, 128]
  model_seed: 0
  archs: [u_qrnet, v_nn]
