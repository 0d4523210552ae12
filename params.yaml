# pernn: the ONLY configuration file. One top-level section per stage (DVC tracks each stage's
# keys, so changing a key reruns only the stages that read it), plus shared sections.

tracking:
  uri: sqlite:///mlflow.db        # MLflow tracking store at the repository root (gitignored)
  enabled: true
