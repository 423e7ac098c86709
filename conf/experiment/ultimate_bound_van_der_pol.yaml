# @package _global_
# Section 5 on Van der Pol (src/analysis/section5/__main__.py), as
# experiments/van_der_pol/ultimate_bound/ holds it, and as dvc's ultimate_bound@van_der_pol
# stage runs it:
#   python -m src.analysis.section5 experiment=ultimate_bound_van_der_pol
# Every recorded model whose file is here (or in the store); the search against sampling for
# every architecture at 8 and 32 trajectories, seed 0.
defaults:
  - paper_van_der_pol
search:
  budget: 20
  sizes: [8, 32]
  model_seed: 0
