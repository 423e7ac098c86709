# python -m src.analysis [problem=burgers] [out_dir=experiments/burgers]:
# the finished trials (records and MLflow store) → tables, the paper's Figs. 1–5, claims.md.
defaults:
  - problem: burgers    # the problem whose trials are aggregated (only its name is read)
  - tracking: local
  - paths: default
  - hydra: default
  - _self_

out_dir: experiments/${problem.name}
paths:
  records_dir: ${out_dir}/trials   # the trial records to read (null: the store only)

hydra:
  job:
    name: analysis
