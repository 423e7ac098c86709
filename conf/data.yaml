# python -m src.data problem=burgers split=train seed=3 ntraj=128
defaults:
  - problem: burgers
  - solver: indirect
  # a problem's own solver values: conf/solver_defaults/<method>/<problem>.yaml (if any)
  - optional solver_defaults@solver: ${solver}/${problem}
  - paths: default
  - hydra: default
  - _self_
  - experiment: null   # every set an experiment's sweep reads (see src/data/__main__.py)

split: train            # train | test | any name: each split has its own random streams
seed: 0
ntraj: 8
radius: null            # draw ICs at ‖x0 - x_f‖ = radius: the Monte Carlo set is
                        # split=montecarlo radius=1.2 ntraj=100 (what src.evaluation reads)
n_jobs: 2               # worker processes (one BLAS thread each); -1: every core
progress: true
solve: true             # false: only list the sets and whether each is in the cache
manifest: null          # a file to write the sets' keys and sizes to (DVC's stages read it)

hydra:
  job:
    name: data
  callbacks:
    check:  # every job of a multirun checked before any starts
      _target_: src.config.CheckJobs
      check: src.data.__main__.check_config
