# Hydra's folders of every command, named by the command (hydra.job.name: run, data, analysis)
# so that two commands started in the same second never share one.
run:
  dir: ${paths.log_dir}/${hydra.job.name}/${now:%Y-%m-%d}/${now:%H-%M-%S}-${process_id:}
sweep:
  dir: ${paths.sweep_dir}/${hydra.job.name}/${now:%Y-%m-%d}/${now:%H-%M-%S}-${process_id:}
  subdir: ${hydra.job.num}
