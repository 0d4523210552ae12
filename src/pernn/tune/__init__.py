"""Hyper-parameter tuning with Optuna, for any case study (docs/tuning.md).

- :mod:`pernn.tune.config`: the params sections (``tune:`` how to run, ``tune_<case>:`` what to
  search) as frozen dataclasses.
- :mod:`pernn.overrides`: dotted-key overrides of a model's configuration tree and the
  tuned file (``params/tuned_<case>/<model>.yaml``) the training stages read. No Optuna import:
  training code can use it cheaply.
- :mod:`pernn.tune.space`: a search space resolved against one model's configuration.
- :mod:`pernn.tune.casestudy`: the small interface a case study implements (its objective on
  the validation split) and the registry the worker processes rebuild it from.
- :mod:`pernn.tune.runs`: one MLflow run per trial, nested under the study's parent run.
- :mod:`pernn.tune.worker`: a worker process (several may share one study on PostgreSQL).
- :mod:`pernn.tune.study`: the coordinator: creates the study and the MLflow database once,
  starts the workers, sweeps lost trials, writes the best configuration.
"""
