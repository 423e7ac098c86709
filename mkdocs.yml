# The reference documentation (docs/): `mkdocs build --strict`, or `mkdocs serve` to browse.
site_name: qrlab
site_description: Neural-network optimal feedback control with built-in closed-loop stability
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.superfences
nav:
  - Home: index.md
  - The protocol: protocol.md
  - The paper, section by section:
      - Problems: problems.md
      - Optimal open-loop data: data.md
      - Controllers and training: training.md
      - Closed-loop tests: closed-loop-tests.md
      - Results, figures, claims: results.md
      - Section 5 made quantitative: section5.md
      - Robustness margins: robustness.md
      - Certified regions of attraction: certification.md
      - Adaptive sampling: sampling.md
  - Running studies:
      - Trials, sweeps and MLflow: trials.md
      - The pipeline (dvc repro): pipeline.md
      - SLURM and a tracking server: cluster.md
      - Reproducibility: reproducibility.md
      - Layout: layout.md
      - Benchmarks: benchmarks.md
