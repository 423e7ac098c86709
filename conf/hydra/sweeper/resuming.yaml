# Hydra's basic sweeper, launching only the trials not finished before (src/plugins/…):
# a rerun sends the launcher, e.g. SLURM, no job for a finished trial
_target_: hydra_plugins.qrlab_sweeper.resuming_sweeper.ResumingSweeper
done: src.run.finished_before_job
outcome_file: outcome.json
max_batch_size: null
params: null
