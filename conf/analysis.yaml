# python -m src.analysis [problem=burgers] [out_dir=experiments/burgers]:
# the finished trials of the MLflow store → results tables and the paper's Figs. 2–5.
defaults:
  - problem: burgers    # the problem whose trials are aggregated (only its name is read)
  - tracking: local
  - _self_

out_dir: experiments/${problem.name}

hydra:
  run:
    dir: outputs/analysis/${now:%Y-%m-%d}/${now:%H-%M-%S}-${process_id:}
