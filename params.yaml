# The problems of `dvc repro` (dvc.yaml's stages run for each key). A problem's protocol is its
# experiment config, conf/experiment/paper_<problem>.yaml: change a value there and dvc reruns
# only what depends on it; the sweep itself skips every trial that already has a record
# (experiments/<problem>/trials) or a finished run. Per problem:
#   claims_min_trials: the trials per architecture and size a claim needs (claims.min_trials
#     of the aggregation): the seeds of the problem's protocol
#   ultimate_bound_records: the records section 5 reads (ultimate_bound stage), those whose
#     model files were made beside them; the same folder as in
#     conf/experiment/ultimate_bound_<problem>.yaml
problems:
  burgers:                  # the paper's protocol
    claims_min_trials: 10
    ultimate_bound_records: experiments/burgers/trials
  van_der_pol:              # qrlab's second problem (protocol §1.2), the same pipeline
    claims_min_trials: 10
    ultimate_bound_records: experiments/van_der_pol/trials
  satellite:                # the authors' satellite example, qrlab's third problem
    claims_min_trials: 3
    ultimate_bound_records: experiments/satellite/trials
