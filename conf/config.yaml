# One trial: data → train → evaluate → MLflow run (python -m src.run; -m for a sweep:
#   python -m src.run -m arch=lambda_qrnet,u_qrnet ntraj=8,16,32 seed=0,1,2)
defaults:
  - problem: burgers
  - arch: u_qrnet
  - solver: indirect
  # a problem's own solver values: conf/solver_defaults/<method>/<problem>.yaml (if any)
  - optional solver_defaults@solver: ${solver}/${problem}
  - train: lbfgs
  - sampling: null     # the fixed draw of §2; sampling=failures for adaptive data (conf/sampling/)
  - eval: paper
  - tracking: local
  - paths: default
  - hydra: default
  - _self_
  - experiment: null   # a named protocol: experiment=paper_burgers (conf/experiment/)
  - override hydra/launcher: joblib   # sweep jobs in parallel processes, one per core
  - override hydra/sweeper: resuming  # a rerun launches only the trials still to be done
  - override hydra/help: qrlab

ntraj: 32               # training trajectories (protocol §2: 8, 16, 32, 64, 128)
seed: 0                 # the trial: training-set initial conditions and weight initialisation
threads: 1              # torch and BLAS threads of the job (a sweep runs one job per core)
n_jobs: -1              # BVP workers when a data set has to be solved first (-1: every core)
progress: true
require_clean_tree: false   # refuse a checkout with uncommitted changes: the protocol
                            # experiments (paper_*, jac_*) set it, so that their records come
                            # from committed code; =false there for a development run

hydra:
  # the joblib launcher's n_jobs defaults to -1: a worker process per core (jobs run on
  # `threads` threads each); hydra/launcher=submitit_slurm sends the jobs to a SLURM cluster
  job:
    name: run
  callbacks:
    sweep:
      _target_: src.run.SweepCallback
