# A shared MLflow tracking server (mlflow server, e.g. over PostgreSQL): tracking=server
# tracking.uri=http://<host>:5000. Trials take their locks in lock_dir, which must be on a
# filesystem every worker shares (docs/cluster.md); artifacts go where the server keeps them.
uri: http://127.0.0.1:5000
experiment: qrlab
artifact_location: null
lock_dir: data/locks
