# python -m src.analysis.section5 problem=van_der_pol: section 5 over a problem's recorded
# models, whether δ_N < δ⁺ (lemma: ultimate boundedness) predicts the Monte Carlo verdict
# (src/analysis/section5/__main__.py). The records name the problem's parameters, the solver and the
# test set; the models come from paths.models_dir or the store.
defaults:
  - problem: burgers    # whose records are read (only its name)
  - tracking: local
  - paths: default
  - hydra: default
  - _self_
  - experiment: null    # experiment=paper_<problem>: its problem and records folder

radii: [0.2, 0.4, 0.6, 0.8, 1.0, 1.2]   # the balls B_r of the lemma (the problem's norm)
theta: 0.5                              # θ of eq: ultimate bound error condition, in (0, 1)
curve_seed: 0                           # δ_N-against-N figures for this seed's models (null: none)
search:                                 # the worst-case error search (src/analysis/section5/worst_case.py)
  budget: 0            # open-loop solves per search and per sampling (0: no search)
  seeds: [0, 1, 2]     # the optimiser's and the sampler's seeds
  sizes: [8, 128]      # the models searched: these training-set sizes ...
  model_seed: 0        # ... of this seed ...
  archs: null          # ... and these architectures (null: every one)
  radius: null         # the sphere ‖x0 - x_f‖ = r searched; null: the Monte Carlo radius
out_dir: experiments/${problem.name}/ultimate_bound
paths:
  records_dir: experiments/${problem.name}/trials

hydra:
  job:
    name: max_error
  callbacks:
    check:  # the settings checked before Hydra makes the run's folder
      _target_: src.config.CheckJobs
      check: src.analysis.section5.__main__.check_config
