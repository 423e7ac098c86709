# python -m src.run --help: the commands a user types, the groups to choose from, the config
app_name: qrlab
header: |
  qrlab: a neural-network optimal feedback controller with closed-loop stability, trained
  on Pontryagin (BVP) data and tested in closed loop, one MLflow run per trial.
footer: |
  Docs: docs/ (mkdocs serve). Hydra's own options: --hydra-help.
template: |
  ${hydra.help.header}
  == Commands ==
    python -m src.run problem=van_der_pol arch=u_qrnet ntraj=32 seed=0   one trial
    python -m src.run -m arch=lambda_qrnet,u_qrnet ntraj=8,16,32         a sweep (-m): every combination
    python -m src.run -m experiment=paper_burgers                        a protocol of the paper
    python -m src.run -m experiment=smoke                                a one-minute sweep
    python -m src.data problem=burgers split=train ntraj=32              a data set alone
    python -m src.analysis problem=burgers                               tables, figures, claims
    mlflow ui --backend-store-uri sqlite:///mlflow.db --workers 1        the runs, in a browser
    dvc repro                                                            the whole pipeline

  == Groups (group=option) ==
  ${qrlab_groups:}

  == Settings (key=value; these are the defaults) ==
  $CONFIG
  ${hydra.help.footer}
