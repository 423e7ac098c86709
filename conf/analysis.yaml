# python -m src.analysis [problem=burgers] [out_dir=experiments/burgers]:
# the finished trials (records and MLflow store) → tables, the paper's Figs. 1–5, claims.md.
defaults:
  - problem: burgers    # the problem whose trials are aggregated (only its name is read)
  - tracking: local
  - _self_

out_dir: experiments/${problem.name}
records_dir: ${out_dir}/trials   # trial records (a sweep's records_dir); null: the store only

hydra:
  run:
    dir: outputs/analysis/${now:%Y-%m-%d}/${now:%H-%M-%S}-${process_id:}
