# MLflow store: a SQLite file and an artifact folder (relative to where the command is run).
# Browse with: mlflow ui --backend-store-uri sqlite:///mlflow.db
uri: sqlite:///mlflow.db
experiment: qrlab
artifact_location: mlartifacts
lock_dir: null     # the store's lock files (null: mlflow.db.locks/ beside the SQLite file)
