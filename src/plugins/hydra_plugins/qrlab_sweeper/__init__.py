"""qrlab's Hydra sweeper (:class:`~.resuming_sweeper.ResumingSweeper`), found by Hydra's plugin
scan of the ``hydra_plugins`` namespace: :func:`src.cli.hydra_cli` puts ``src/plugins`` on
``sys.path`` before Hydra starts."""
