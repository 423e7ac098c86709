# dvc repro: datasets → sweep (MLflow runs and trial records) → tables, figures and the
# claims report (experiments/<problem>/).
# Values come from params.yaml; the data stages' outputs are DVC-cached directories of the
# dataset cache, kept between runs (persist) so that a rerun solves only what is missing;
# the sweep's MLflow store is kept too, so a rerun skips every trial already finished.
stages:
  test_set:
    cmd: >-
      python -m src.data problem=${problem} split=test seed=${eval.test_seed}
      ntraj=${eval.test_ntraj} n_jobs=${n_jobs} progress=false
    deps: [src/data, src/problems, src/control, src/settings.py, src/config.py, src/files.py,
           src/provenance.py, conf/data.yaml, conf/problem, conf/solver, conf/solver_defaults]
    params: [problem, eval.test_seed, eval.test_ntraj]
    outs:
      - data/cache/${problem}/test:
          persist: true
  montecarlo_set:
    cmd: >-
      python -m src.data problem=${problem} split=montecarlo seed=${eval.mc_seed}
      ntraj=${eval.mc_count} radius=${eval.mc_radius} n_jobs=${n_jobs} progress=false
    deps: [src/data, src/problems, src/control, src/settings.py, src/config.py, src/files.py,
           src/provenance.py, conf/data.yaml, conf/problem, conf/solver, conf/solver_defaults]
    params: [problem, eval.mc_seed, eval.mc_count, eval.mc_radius]
    outs:
      - data/cache/${problem}/montecarlo:
          persist: true
  train_sets:
    # every size of every seed, so that the sweep only reads this folder (a set of N is the
    # first N trajectories: the largest size solves them all, the others are assembled)
    cmd: >-
      python -m src.data -m problem=${problem} split=train seed=${sweep.seeds}
      ntraj=${sweep.sizes} n_jobs=${n_jobs} progress=false
    deps: [src/data, src/problems, src/control, src/settings.py, src/config.py, src/files.py,
           src/provenance.py, conf/data.yaml, conf/problem, conf/solver, conf/solver_defaults]
    params: [problem, sweep.seeds, sweep.sizes]
    outs:
      - data/cache/${problem}/train:
          persist: true
  sweep:
    # jobs start in the order of the product, sizes outermost: with the sizes and the value
    # models first in params.yaml, the longest trials start first and both cores stay busy
    cmd: >-
      python -m src.run -m problem=${problem} ntraj=${sweep.sizes} arch=${sweep.archs}
      seed=${sweep.seeds} train.max_iter=${sweep.max_iter}
      train.dtype=${sweep.dtype} eval.test_seed=${eval.test_seed}
      eval.test_ntraj=${eval.test_ntraj} eval.mc_seed=${eval.mc_seed}
      eval.mc_count=${eval.mc_count} eval.mc_radius=${eval.mc_radius}
      records_dir=experiments/${problem}/trials progress=false
      && python -m src.run -m problem=${problem} arch=lqr ntraj=${sweep.sizes} seed=0
      eval.test_seed=${eval.test_seed} eval.test_ntraj=${eval.test_ntraj}
      eval.mc_seed=${eval.mc_seed} eval.mc_count=${eval.mc_count}
      eval.mc_radius=${eval.mc_radius} records_dir=experiments/${problem}/trials progress=false
    deps:
      - src/problems
      - src/control
      - src/data
      - src/models
      - src/training
      - src/evaluation
      - src/tracking
      - src/trial.py
      - src/run.py
      - src/runtime.py
      - src/settings.py
      - src/config.py
      - src/provenance.py
      - src/files.py
      - conf
      - data/cache/${problem}/test
      - data/cache/${problem}/montecarlo
      - data/cache/${problem}/train
    params: [problem, sweep, eval]
    outs:
      - mlflow.db:
          cache: false
          persist: true
      - mlartifacts:
          cache: false
          persist: true
      # a record per finished trial, committed: a trial recorded here is never run again,
      # so a protocol can be finished in parts and aggregated from a fresh clone
      - experiments/${problem}/trials:
          cache: false
          persist: true
  aggregate:
    cmd: python -m src.analysis problem=${problem} out_dir=experiments/${problem}
    # Fig. 1 replays a model: the code that simulates it is a dependency too
    deps:
      - mlflow.db
      - experiments/${problem}/trials
      - src/analysis
      - src/tracking
      - src/evaluation
      - src/models
      - src/problems
      - src/settings.py
      - src/config.py
      - conf/analysis.yaml
    params: [problem]
    outs:
      - experiments/${problem}/results.csv: {cache: false}
      - experiments/${problem}/training_time.csv: {cache: false}
      - experiments/${problem}/summary.csv: {cache: false}
      - experiments/${problem}/claims.md: {cache: false}
      - experiments/${problem}/claims.json: {cache: false}
      - experiments/${problem}/fig1_closed_loop.png: {cache: false}
      - experiments/${problem}/fig1:   # Fig. 1's model, kept to redraw it from a clone
          cache: false
          persist: true
      - experiments/${problem}/fig2_training_time.png: {cache: false}
      - experiments/${problem}/fig3_eigenvalues.png: {cache: false}
      - experiments/${problem}/fig4_final_state.png: {cache: false}
      - experiments/${problem}/fig5_suboptimality.png: {cache: false}
