# The problems of `dvc repro` (dvc.yaml's stages run for each key). A problem's protocol is its
# experiment config, conf/experiment/paper_<problem>.yaml: change a value there and dvc reruns
# only what depends on it; the sweep itself skips every trial that already has a record
# (experiments/<problem>/trials) or a finished run. Per problem:
#   ultimate_bound_records: the records section 5 reads (ultimate_bound stage), those whose
#     model files were made beside them; the same folder as in
#     conf/experiment/ultimate_bound_<problem>.yaml
problems:
  burgers:                  # the paper's protocol
    ultimate_bound_records: experiments/burgers/reproduced/trials
  van_der_pol:              # qrlab's second problem (protocol §1.2), the same pipeline
    ultimate_bound_records: experiments/van_der_pol/trials
  satellite:                # the authors' satellite example, qrlab's third problem
    ultimate_bound_records: experiments/satellite/trials
