# dvc repro: per problem of params.yaml, datasets → sweep (trial records, and runs in the
# MLflow store) → tables, figures and the claims report (experiments/<problem>/).
# `dvc repro aggregate@burgers` runs one problem's stages only.
# The data stages' outputs are DVC-cached directories of the dataset cache, kept between runs
# (persist) so that a rerun solves only what is missing; the sweep's trial records are kept
# and committed, so a rerun (or a fresh clone) skips every trial already recorded. The MLflow
# store (mlflow.db, mlartifacts/) is shared by the problems and is not a DVC output: it is
# for browsing (mlflow ui); the records are the results.
stages:
  test_set:
    foreach: ${problems}
    do:
      cmd: >-
        python -m src.data problem=${key} split=test seed=${item.eval.test_seed}
        ntraj=${item.eval.test_ntraj} n_jobs=${item.n_jobs} progress=false
      deps: &data_code
        - src/data
        - src/problems
        - src/control
        - src/settings.py
        - src/config.py
        - src/files.py
        - src/keys.py
        - src/provenance.py
        - src/runtime.py
        - conf/data.yaml
        - conf/problem
        - conf/solver
        - conf/solver_defaults
      params:
        - problems.${key}.eval.test_seed
        - problems.${key}.eval.test_ntraj
      outs:
        - data/cache/${key}/test:
            persist: true
  montecarlo_set:
    foreach: ${problems}
    do:
      cmd: >-
        python -m src.data problem=${key} split=montecarlo seed=${item.eval.mc_seed}
        ntraj=${item.eval.mc_count} radius=${item.eval.mc_radius} n_jobs=${item.n_jobs}
        progress=false
      deps: *data_code
      params:
        - problems.${key}.eval.mc_seed
        - problems.${key}.eval.mc_count
        - problems.${key}.eval.mc_radius
      outs:
        - data/cache/${key}/montecarlo:
            persist: true
  train_sets:
    # every size of every seed, so that the sweep only reads this folder (a set of N is the
    # first N trajectories: the largest size solves them all, the others are assembled)
    foreach: ${problems}
    do:
      cmd: >-
        python -m src.data -m problem=${key} split=train seed=${item.sweep.seeds}
        ntraj=${item.sweep.sizes} n_jobs=${item.n_jobs} progress=false
      deps: *data_code
      params:
        - problems.${key}.sweep.seeds
        - problems.${key}.sweep.sizes
      outs:
        - data/cache/${key}/train:
            persist: true
  sweep:
    # jobs start in the order of the product, sizes outermost: with the sizes and the value
    # models first in params.yaml, the longest trials start first and both cores stay busy
    foreach: ${problems}
    do:
      cmd: >-
        python -m src.run -m problem=${key} ntraj=${item.sweep.sizes} arch=${item.sweep.archs}
        seed=${item.sweep.seeds} train.max_iter=${item.sweep.max_iter}
        train.dtype=${item.sweep.dtype} eval.test_seed=${item.eval.test_seed}
        eval.test_ntraj=${item.eval.test_ntraj} eval.mc_seed=${item.eval.mc_seed}
        eval.mc_count=${item.eval.mc_count} eval.mc_radius=${item.eval.mc_radius}
        records_dir=experiments/${key}/trials progress=false
        && python -m src.run -m problem=${key} arch=lqr ntraj=${item.sweep.sizes} seed=0
        eval.test_seed=${item.eval.test_seed} eval.test_ntraj=${item.eval.test_ntraj}
        eval.mc_seed=${item.eval.mc_seed} eval.mc_count=${item.eval.mc_count}
        eval.mc_radius=${item.eval.mc_radius} records_dir=experiments/${key}/trials
        progress=false
      deps:
        - src/problems
        - src/control
        - src/data
        - src/models
        - src/training
        - src/evaluation
        - src/tracking
        - src/trial
        - src/keys.py
        - src/run.py
        - src/runtime.py
        - src/settings.py
        - src/config.py
        - src/provenance.py
        - src/files.py
        - conf
        - data/cache/${key}/test
        - data/cache/${key}/montecarlo
        - data/cache/${key}/train
      params:
        - problems.${key}.sweep
        - problems.${key}.eval
      outs:
        # a record per finished trial, committed: a trial recorded here is never run again,
        # so a protocol can be finished in parts and aggregated from a fresh clone
        - experiments/${key}/trials:
            cache: false
            persist: true
  aggregate:
    foreach: ${problems}
    do:
      cmd: python -m src.analysis problem=${key} out_dir=experiments/${key}
      # Fig. 1 replays a model: the code that simulates it is a dependency too
      deps:
        - experiments/${key}/trials
        - src/analysis
        - src/tracking
        - src/evaluation
        - src/models
        - src/problems
        - src/settings.py
        - src/config.py
        - conf/analysis.yaml
      outs:
        - experiments/${key}/training_time.csv: {cache: false}
        - experiments/${key}/summary.csv: {cache: false}
        - experiments/${key}/claims.md: {cache: false}
        - experiments/${key}/claims.json: {cache: false}
        - experiments/${key}/fig1:   # Fig. 1's model, kept to redraw it from a clone
            cache: false
            persist: true
      # dvc metrics show / diff: the headline numbers per architecture and size
      metrics:
        - experiments/${key}/metrics.json: {cache: false}
      # dvc plots show / diff: the paper's figures as images, and each model's extra cost
      # against its test error drawn by DVC from the results table (Fig. 5's data)
      plots:
        - experiments/${key}/results.csv:
            cache: false
            template: scatter
            x: u_relative_mean_l2
            y: mean_percent_extra_cost
            title: extra cost (%) against relative test error, one point per model
        - experiments/${key}/fig1_closed_loop.png: {cache: false}
        - experiments/${key}/fig2_training_time.png: {cache: false}
        - experiments/${key}/fig3_eigenvalues.png: {cache: false}
        - experiments/${key}/fig4_final_state.png: {cache: false}
        - experiments/${key}/fig5_suboptimality.png: {cache: false}
