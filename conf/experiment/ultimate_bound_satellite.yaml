# @package _global_
# Section 5 on the satellite (src/analysis/section5/__main__.py), as
# experiments/satellite/ultimate_bound/ holds it, and as dvc's ultimate_bound@satellite stage
# runs it:
#   python -m src.analysis.section5 experiment=ultimate_bound_satellite
# Every recorded model whose file is here (or in the store); no search.
defaults:
  - paper_satellite
