# python -m src.analysis [problem=burgers] [out_dir=experiments/burgers]:
# the finished trials (records and MLflow store) → tables, the paper's Figs. 1–5, claims.md.
defaults:
  - problem: burgers    # the problem whose trials are aggregated (only its name is read)
  - tracking: local
  - paths: default
  - hydra: default
  - _self_

out_dir: experiments/${problem.name}
allow_edited_code: false   # true: aggregate trials computed from edited or uncommitted code too
                           # (development; the claims report counts them)
claims:                 # the claims check's thresholds (src/analysis/claims.py, ClaimSettings)
  min_trials: 10        # a size counts once every architecture of a claim has this many trials
  zero_factor: 10.0     # "zero up to integration tolerance": at most this × LQR's final norm
  well_above: 10.0      # QRnet's steady states "well above": this × λ-/u-QRnet's, at least
  qrnet_paper_failures: 2.0     # "all but about 2 of 50": the paper's QRnet failures per 50
  qrnet_failure_tolerance: 1.0  # ours per 50 within this of the paper's
  alpha: 0.05           # the tests' level (Fisher, Spearman, Mann-Whitney)
  eigenvalue_tol: 1.0e-6        # the jac variants' eigenvalue against LQR's, relative
paths:
  records_dir: ${out_dir}/trials   # the trial records to read (null: the store only)

hydra:
  job:
    name: analysis
  callbacks:
    check:  # the settings checked before Hydra makes the run's folder
      _target_: src.config.CheckJobs
      check: src.analysis.__main__.check_config
