# The problems of `dvc repro` (dvc.yaml's stages run for each). A problem's protocol is its
# experiment config, conf/experiment/paper_<problem>.yaml: change a value there and dvc reruns
# only what depends on it; the sweep itself skips every trial that already has a record
# (experiments/<problem>/trials) or a finished run.
problems:
  - burgers                 # the paper's protocol
  - van_der_pol             # qrlab's second problem (protocol §1.2), the same pipeline
