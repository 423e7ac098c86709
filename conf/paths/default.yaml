# Where the commands read and write: relative to where a command is run, or absolute.
cache_dir: data/cache     # datasets (src.data; src.run solves a missing set there first)
models_dir: data/models   # trained models by model key, so that a rerun retrains nothing
records_dir: null         # a record per finished trial (src/tracking/records.py): a trial with
                          # a record here counts as finished, whatever the store holds
log_dir: outputs          # Hydra's folder per run: <log_dir>/<command>/<date>/<time>-<pid>
sweep_dir: multirun       # … and per multirun (a subfolder per job)
