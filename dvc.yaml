# dvc repro: per problem of params.yaml (its keys), datasets → sweep (trial records, and runs in the
# MLflow store) → tables, figures and the claims report (experiments/<problem>/).
# `dvc repro aggregate@burgers` runs one problem's stages only.
# A problem's protocol is its experiment config, conf/experiment/paper_<problem>.yaml (the
# sweep's lists, training and evaluation settings, where the records go), tracked here as the
# stages' parameters: `dvc params diff` shows a change, `dvc exp run -S` sets one.
# The datasets stage's output is the problem's DVC-cached folder of the dataset cache, kept
# between runs (persist) so that a rerun solves only what is missing, and its manifest
# (experiments/<problem>/datasets.json: the sets' keys), which the later stages depend on;
# a fresh clone shows the datasets stage as to be run and the rest as waiting. The sweep's trial
# records are kept and committed, so a rerun (or a fresh clone) skips every trial already
# recorded. The MLflow store (mlflow.db, mlartifacts/) is shared by the problems and is not a
# DVC output: it is for browsing (mlflow ui); the records are the results.
stages:
  datasets:
    # the test and Monte Carlo sets, and every training set of every seed of the sweep
    foreach: ${problems}
    do:
      cmd: >-
        python -m src.data experiment=paper_${key} progress=false
        manifest=experiments/${key}/datasets.json
      deps:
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
        - conf/paths
        - conf/problem
        - conf/solver
        - conf/solver_defaults
      params:
        - conf/experiment/paper_${key}.yaml:
            - eval.test_seed
            - eval.test_ntraj
            - eval.mc_seed
            - eval.mc_count
            - eval.mc_radius
            - hydra.sweeper.params.seed
            - hydra.sweeper.params.ntraj
      outs:
        - data/cache/${key}:
            persist: true
        # the sets by key and size, committed: the later stages depend on it, not on the
        # cache folder, which a fresh clone lacks until this stage has run
        - experiments/${key}/datasets.json:
            cache: false
  sweep:
    # every trial of the experiment, then LQR once per size; jobs start in the order of the
    # experiment's lists (sizes outermost, the value models first: the longest trials first)
    foreach: ${problems}
    do:
      cmd: >-
        python -m src.run -m experiment=paper_${key}
        && python -m src.run -m experiment=paper_${key} arch=lqr seed=0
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
        - conf/config.yaml
        - conf/arch
        - conf/eval
        - conf/paths
        - conf/problem
        - conf/solver
        - conf/solver_defaults
        - conf/train
        - conf/tracking
        - experiments/${key}/datasets.json
      params:
        - conf/experiment/paper_${key}.yaml:
      outs:
        # a record per finished trial, committed: a trial recorded here is never run again,
        # so a protocol can be finished in parts and aggregated from a fresh clone
        - experiments/${key}/trials:
            cache: false
            persist: true
  aggregate:
    foreach: ${problems}
    do:
      cmd: python -m src.analysis problem=${key} claims.min_trials=${item.claims_min_trials}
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
        - experiments/${key}/metrics.json: {cache: false}   # every headline number
      # dvc metrics show / diff: a row per architecture (its Monte Carlo-stable fraction and
      # median test error per size) and one of the claims' verdicts
      metrics:
        - experiments/${key}/metrics/claims.json: {cache: false}
        - experiments/${key}/metrics/v_nn.json: {cache: false}
        - experiments/${key}/metrics/qrnet.json: {cache: false}
        - experiments/${key}/metrics/sqrnet.json: {cache: false}
        - experiments/${key}/metrics/lambda_nn.json: {cache: false}
        - experiments/${key}/metrics/lambda_qrnet.json: {cache: false}
        - experiments/${key}/metrics/lambda_jac_qrnet.json: {cache: false}
        - experiments/${key}/metrics/u_nn.json: {cache: false}
        - experiments/${key}/metrics/u_qrnet.json: {cache: false}
        - experiments/${key}/metrics/u_jac_qrnet.json: {cache: false}
        - experiments/${key}/metrics/lqr.json: {cache: false}
      # dvc plots show / diff: the paper's figures as images, and each model's extra cost
      # against its test error drawn by DVC from the results table (Fig. 5's data)
      plots:
        - experiments/${key}/results.csv:
            cache: false
            template: .dvc/plots/scatter_by_arch.json   # coloured by architecture
            x: u_relative_mean_l2
            y: mean_percent_extra_cost
            title: extra cost (%) against relative test error, one point per model
        - experiments/${key}/fig1_closed_loop.png: {cache: false}
        - experiments/${key}/fig2_training_time.png: {cache: false}
        - experiments/${key}/fig3_eigenvalues.png: {cache: false}
        - experiments/${key}/fig4_final_state.png: {cache: false}
        - experiments/${key}/fig5_suboptimality.png: {cache: false}
  ultimate_bound:
    # section 5 over a problem's models (src/analysis/section5/__main__.py): does δ_N < δ⁺ of
    # lemma: ultimate boundedness predict the Monte Carlo verdict? The records are the
    # problem's ultimate_bound_records (params.yaml), the models theirs (the shipped
    # experiments/<problem>/models/, or the store's artifacts; a retraining of the same key is
    # not paired); a model found in neither keeps its row of the committed prediction.csv, so
    # a clone re-runs the stage without retraining anything
    foreach: ${problems}
    do:
      cmd: python -m src.analysis.section5 experiment=ultimate_bound_${key}
      deps:
        - ${item.ultimate_bound_records}
        - experiments/${key}/datasets.json
        - src/analysis/section5
        - src/models
        - src/problems
        - src/control
        - conf/max_error.yaml
      params:
        - conf/experiment/ultimate_bound_${key}.yaml:
      outs:
        - experiments/${key}/ultimate_bound:
            cache: false
            persist: true
  robustness:
    # beyond the paper's tests (src/evaluation/robustness.py): the margins to delay, sampling,
    # noise and model error of a subset of the protocol's models (their trials reuse the
    # sweep's trained models: the model key leaves the evaluation out), LQR's beside them,
    # aggregated with a figure per margin
    foreach: ${problems}
    do:
      cmd: >-
        python -m src.run -m experiment=robustness_${key}
        && python -m src.run -m experiment=robustness_${key} arch=lqr seed=0
        && python -m src.analysis problem=${key} out_dir=experiments/${key}/robustness
        tracking.experiment=qrlab-robustness claims.min_trials=${item.claims_min_trials}
      deps:
        - experiments/${key}/trials
        - experiments/${key}/datasets.json
        - src/evaluation
        - src/analysis
        - src/models
        - src/problems
        - src/control
        - src/trial
        - src/run.py
        - conf/eval
      params:
        - conf/experiment/robustness_${key}.yaml:
      outs:
        - experiments/${key}/robustness:
            cache: false
            persist: true
