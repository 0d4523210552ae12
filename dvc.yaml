# pernn pipeline. Stage scripts live in pipelines/, their settings in params.yaml (one section
# per stage, fine-grained params deps), library code in src/pernn/.
vars:
  - python: .venv/bin/python      # the project venv (make setup); DVC does not activate it

stages:
  # --- flux-tower data (docs/flux.md): one stage per site and step -------------------------
  fetch_flux:
    foreach: ${flux_sites}
    do:
      cmd: ${python} pipelines/fetch_flux.py ${key} data/raw/flux/${key}/${item.file}
      deps:
        - pipelines/fetch_flux.py
        - src/pernn/flux/fetch.py
      params:
        - flux_sites.${key}.file
        - flux_sites.${key}.sha256
        - flux_sites.${key}.source
        - fetch_flux
      outs:
        - data/raw/flux/${key}/${item.file}:
            persist: true         # kept when the stage reruns: no new download if the sha256 matches

  ingest_flux:
    foreach: ${flux_sites}
    do:
      cmd: >-
        ${python} pipelines/ingest_flux.py ${key} data/raw/flux/${key}/${item.file}
        data/interim/flux/${key}/ingested.parquet
      deps:
        - pipelines/ingest_flux.py
        - src/pernn/flux/readers.py
        - src/pernn/schema.py
        - data/raw/flux/${key}/${item.file}
      params:
        - flux_sites.${key}.format
        - flux_sites.${key}.meta
        - flux_sites.${key}.step_minutes
        - flux_sites.${key}.columns
        - flux_sites.${key}.units
        - flux_sites.${key}.tau_sign
        - flux_sites.${key}.reader_options
        - ingest_flux
      outs:
        - data/interim/flux/${key}/ingested.parquet

  validate_flux:
    foreach: ${flux_sites}
    do:
      cmd: >-
        ${python} pipelines/validate_flux.py ${key} data/interim/flux/${key}/ingested.parquet
        reports/flux/${key}/validation.json reports/flux/${key}/validation.md
      deps:
        - pipelines/validate_flux.py
        - src/pernn/flux/validate.py
        - src/pernn/checks.py
        - data/interim/flux/${key}/ingested.parquet
      params:
        - flux_sites.${key}.meta
        - flux_sites.${key}.step_minutes
        - validate_flux
      metrics:
        - reports/flux/${key}/validation.json:
            cache: false
      outs:
        - reports/flux/${key}/validation.md:
            cache: false

  clean_flux:
    foreach: ${flux_sites}
    do:
      cmd: >-
        ${python} pipelines/clean_flux.py ${key} data/interim/flux/${key}/ingested.parquet
        data/interim/flux/${key}/clean.parquet reports/flux/${key}/clean.json
      deps:
        - pipelines/clean_flux.py
        - src/pernn/flux/clean.py
        - data/interim/flux/${key}/ingested.parquet
        - reports/flux/${key}/validation.json   # runs after (and only if) validation passed
      params:
        - flux_sites.${key}.step_minutes
        - clean_flux
      outs:
        - data/interim/flux/${key}/clean.parquet
      metrics:
        - reports/flux/${key}/clean.json:
            cache: false

  partition_flux:                 # nighttime partitioning as REddyProc (docs/partitioning.md)
    foreach: ${flux_sites}
    do:
      cmd: >-
        ${python} pipelines/partition_flux.py --in data/interim/flux/${key}/clean.parquet
        --out data/processed/flux/${key}/partitioned.parquet
        --report reports/flux/${key}/partition.json
        --windows data/processed/flux/${key}/partition_windows.csv
      deps:
        - pipelines/partition_flux.py
        - src/pernn/flux/partition.py
        - src/pernn/flux/partition_config.py
        - src/pernn/flux/lloyd_taylor.py
        - src/pernn/flux/solar.py
        - data/interim/flux/${key}/clean.parquet
      params:
        - partition_flux
      outs:
        - data/processed/flux/${key}/partitioned.parquet
        - data/processed/flux/${key}/partition_windows.csv
      metrics:
        - reports/flux/${key}/partition.json:
            cache: false

  partition_day_flux:             # daytime partitioning as REddyProc (docs/partitioning.md)
    foreach: ${flux_sites}
    do:
      cmd: >-
        ${python} pipelines/partition_day_flux.py --in data/interim/flux/${key}/clean.parquet
        --out data/processed/flux/${key}/partitioned_day.parquet
        --report reports/flux/${key}/partition_day.json
        --windows data/processed/flux/${key}/partition_day_windows.csv
      deps:
        - pipelines/partition_day_flux.py
        - src/pernn/flux/daytime.py
        - src/pernn/flux/lloyd_taylor.py
        - src/pernn/flux/solar.py
        - src/pernn/baselines/mds.py
        - data/interim/flux/${key}/clean.parquet
      params:
        - partition_day_flux
      outs:
        - data/processed/flux/${key}/partitioned_day.parquet
        - data/processed/flux/${key}/partition_day_windows.csv
      metrics:
        - reports/flux/${key}/partition_day.json:
            cache: false

  report_partition:               # the daytime partitioning against its references
    cmd: >-
      ${python} pipelines/report_partition.py --references references/flux
      --day-report reports/flux/US-Tw3/partition_day.json
      --day-report reports/flux/FR-Hes/partition_day.json
      --out reports/partitioning.md
    deps:
      - pipelines/report_partition.py
      - src/pernn/flux/partition_report.py
      - references/flux
      - reports/flux/US-Tw3/partition_day.json   # one per site of flux_sites (checked)
      - reports/flux/FR-Hes/partition_day.json
    params:
      - flux_sites
    outs:
      - reports/partitioning.md:
          cache: false

  targets_flux:
    foreach: ${flux_sites}
    do:
      cmd: >-
        ${python} pipelines/targets_flux.py data/processed/flux/${key}/partitioned.parquet
        data/processed/flux/${key}/targets.parquet
      deps:
        - pipelines/targets_flux.py
        - src/pernn/flux/targets.py
        - data/processed/flux/${key}/partitioned.parquet
      params:
        - targets_flux
      outs:
        - data/processed/flux/${key}/targets.parquet

  features_flux:
    foreach: ${flux_sites}
    do:
      cmd: >-
        ${python} pipelines/features_flux.py data/processed/flux/${key}/targets.parquet
        data/processed/flux/${key}/features.parquet
      deps:
        - pipelines/features_flux.py
        - src/pernn/flux/features.py
        - data/processed/flux/${key}/targets.parquet
      params:
        - features_flux
      outs:
        - data/processed/flux/${key}/features.parquet

  split_flux:
    foreach: ${flux_sites}
    do:
      cmd: >-
        ${python} pipelines/split_flux.py ${key} data/processed/flux/${key}/features.parquet
        data/processed/flux/${key} reports/flux/${key}/split.json
      deps:
        - pipelines/split_flux.py
        - src/pernn/flux/split.py
        - data/processed/flux/${key}/features.parquet
      params:
        - flux_sites.${key}.split
        - split_flux
      outs:
        - data/processed/flux/${key}/model_table.parquet
        - data/processed/flux/${key}/train.parquet
        - data/processed/flux/${key}/val.parquet
        - data/processed/flux/${key}/test.parquet
        - data/processed/flux/${key}/scalers.json
      metrics:
        - reports/flux/${key}/split.json:
            cache: false

  # --- TORCS (docs/torcs.md): expert demonstrations in the real simulator -------------------
  collect_torcs:
    cmd: ${python} pipelines/collect_torcs.py data/raw/torcs reports/collect_torcs.json
    deps:
      - pipelines/collect_torcs.py
      - src/pernn/torcs/collect.py
      - src/pernn/torcs/episode.py
      - src/pernn/torcs/bridge.py
      - src/pernn/torcs/race.py
      - src/pernn/torcs/tracks.py
      - src/pernn/torcs/config.py
      - torcs/robot
    params:
      - torcs.car
      - torcs.sensors
      - torcs.termination
      - torcs.grid
      - torcs.expert
      - collect_torcs
    outs:
      - data/raw/torcs
    metrics:
      - reports/collect_torcs.json:
          cache: false

  # --- TORCS steering case study (docs/steering.md): data, models x seeds, live tests, report --
  ingest_torcs:
    cmd: >-
      ${python} pipelines/ingest_torcs.py data/interim/torcs/ingested.parquet
      metrics/steering/data/ingest.json
    deps:
      - pipelines/ingest_torcs.py
      - src/pernn/steering/ingest.py
      - src/pernn/steering/columns.py
      - src/pernn/steering/config.py   # the sources' column maps
      - src/pernn/torcs/scr.py
      - data/raw/torcs
    params:
      - ingest_torcs
    outs:
      - data/interim/torcs/ingested.parquet
    metrics:
      - metrics/steering/data/ingest.json:
          cache: false

  validate_torcs:
    cmd: >-
      ${python} pipelines/validate_torcs.py data/interim/torcs/ingested.parquet
      metrics/steering/data/validation.json metrics/steering/data/validation.md
    deps:
      - pipelines/validate_torcs.py
      - src/pernn/steering/validate.py
      - src/pernn/steering/columns.py
      - src/pernn/checks.py
      - data/interim/torcs/ingested.parquet
    params:
      - validate_torcs
    metrics:
      - metrics/steering/data/validation.json:
          cache: false
    outs:
      - metrics/steering/data/validation.md:
          cache: false

  clean_torcs:
    cmd: >-
      ${python} pipelines/clean_torcs.py data/interim/torcs/ingested.parquet
      data/interim/torcs/clean.parquet metrics/steering/data/clean.json
    deps:
      - pipelines/clean_torcs.py
      - src/pernn/steering/clean.py
      - src/pernn/steering/columns.py
      - src/pernn/steering/validate.py  # the validation outcome's table digest
      - data/interim/torcs/ingested.parquet
      - metrics/steering/data/validation.json   # runs after (and only if) validation passed
    params:
      - clean_torcs
    outs:
      - data/interim/torcs/clean.parquet
    metrics:
      - metrics/steering/data/clean.json:
          cache: false

  split_steering:                 # splits by track, labels, masks, scenario categories
    cmd: >-
      ${python} pipelines/split_steering.py data/interim/torcs/clean.parquet
      data/processed/steering metrics/steering/data/split.json
    deps:
      - pipelines/split_steering.py
      - src/pernn/steering/features.py
      - src/pernn/steering/metrics.py
      - src/pernn/steering/columns.py
      - data/interim/torcs/clean.parquet
    params:
      - split_steering
      - steering_metrics
      - torcs.sensors
    outs:
      - data/processed/steering/train.parquet
      - data/processed/steering/val.parquet
      - data/processed/steering/test.parquet
    metrics:
      - metrics/steering/data/split.json:
          cache: false


  configure_steering:             # each model's resolved configuration (what its stages run with)
    cmd: ${python} pipelines/configure.py steering params/resolved/steering
    deps:
      - pipelines/configure.py
      - src/pernn/steering/config.py
      - src/pernn/train/runs.py
    params:
      - steering_models
      - steering_physics
      - split_steering.features
      - torcs.car
      - train_steering
    outs:
      - params/resolved/steering:
          cache: false            # small, readable, versioned in git

  tune_steering:                  # one Optuna study per model (docs/tuning.md); budget 0 = no-op
    foreach: ${train_steering.models}
    do:
      cmd: >-
        ${python} pipelines/tune_steering.py --model ${item}
        --out params/tuned_steering/${item}.yaml --metrics metrics/steering/tune/${item}.json
      deps:
        - pipelines/tune_steering.py
        - src/pernn/tune
        - src/pernn/steering/stages.py
        - src/pernn/steering/train.py
        - src/pernn/steering/data.py
        - src/pernn/steering/policy.py
        - src/pernn/steering/config.py
        - src/pernn/steering/car.py
        - src/pernn/nn
        - src/pernn/train
        - data/processed/steering/train.parquet   # train and validation tracks; never test
        - data/processed/steering/val.parquet
        - metrics/steering/data/split.json
        - params/resolved/steering/${item}.yaml   # the model's entry, phases, train keys, seeds
      params:                     # not `tune:` (storage, workers): how, not what
        - steering_data
        - tune_steering
      outs:
        - params/tuned_steering/${item}.yaml:
            cache: false          # small, readable, versioned in git
      metrics:
        - metrics/steering/tune/${item}.json:
            cache: false

  train_steering:                 # one stage per model; its seeds train inside it
    foreach: ${train_steering.models}
    do:
      cmd: >-
        ${python} pipelines/train_steering.py --model ${item} --data data/processed/steering
        --split metrics/steering/data/split.json --out models/steering/${item}
        --metrics metrics/steering/train/${item}.json --curves metrics/steering/curves/${item}
        --tuned params/tuned_steering/${item}.yaml
        --config params/resolved/steering/${item}.yaml
      deps:
        - pipelines/train_steering.py
        - src/pernn/steering/stages.py
        - src/pernn/steering/train.py
        - src/pernn/steering/data.py
        - src/pernn/steering/policy.py
        - src/pernn/steering/config.py
        - src/pernn/steering/car.py
        - src/pernn/nn
        - src/pernn/train
        - src/pernn/overrides.py
        - data/processed/steering/train.parquet
        - data/processed/steering/val.parquet
        - metrics/steering/data/split.json
        - params/tuned_steering/${item}.yaml
        - params/resolved/steering/${item}.yaml   # the model's entry, phases, train keys, seeds
      params:
        - train_steering.use_tuned
      outs:
        - models/steering/${item}
      metrics:
        - metrics/steering/train/${item}.json:
            cache: false
      plots:
        - metrics/steering/curves/${item}:
            cache: false
            x: global_epoch
            y: val/steer_mae

  evaluate_steering:              # test MAE + live driving of every seed in real TORCS
    foreach: ${train_steering.models}
    do:
      cmd: >-
        ${python} pipelines/evaluate_steering.py --model ${item}
        --split metrics/steering/data/split.json --models models/steering/${item}
        --data data/processed/steering --train-metrics metrics/steering/train/${item}.json
        --out results/steering/${item} --metrics metrics/steering/eval/${item}.json
      deps:
        - pipelines/evaluate_steering.py
        - src/pernn/steering/stages.py   # run_evaluate
        - src/pernn/steering/live.py
        - src/pernn/steering/evaluate.py
        - src/pernn/steering/control.py
        - src/pernn/steering/policy.py
        - src/pernn/steering/metrics.py
        - src/pernn/torcs/episode.py
        - src/pernn/torcs/bridge.py
        - torcs/robot
        - models/steering/${item}
        - metrics/steering/train/${item}.json
        - data/processed/steering/test.parquet
        - metrics/steering/data/split.json
      params:
        - evaluate_steering
        - steering_metrics
        - steering_physics
        - torcs.car
        - torcs.sensors
        - torcs.termination
        - torcs.expert
        - torcs.grid
      outs:
        - results/steering/${item}
      metrics:
        - metrics/steering/eval/${item}.json:
            cache: false

  evaluate_steering_expert:       # the expert's steering through the same harness
    cmd: >-
      ${python} pipelines/evaluate_steering.py --model expert
      --split metrics/steering/data/split.json --out results/steering/expert
      --metrics metrics/steering/eval/expert.json
    deps:
      - pipelines/evaluate_steering.py
      - src/pernn/steering/stages.py   # run_evaluate
      - src/pernn/steering/live.py
      - src/pernn/steering/evaluate.py
      - src/pernn/steering/control.py
      - src/pernn/steering/metrics.py
      - src/pernn/torcs/episode.py
      - src/pernn/torcs/bridge.py
      - torcs/robot
      - metrics/steering/data/split.json
    params:
      - evaluate_steering
      - steering_metrics
      - steering_physics
      - torcs.car
      - torcs.sensors
      - torcs.termination
      - torcs.expert
      - torcs.grid
    outs:
      - results/steering/expert
    metrics:
      - metrics/steering/eval/expert.json:
          cache: false


  dagger_steering:                # DAgger rounds per model (on-policy data, training tracks only)
    foreach: ${dagger_steering.models}
    do:
      cmd: >-
        ${python} pipelines/dagger_steering.py --model ${item} --data data/processed/steering
        --split metrics/steering/data/split.json --out models/steering_dagger/${item}
        --rounds-data data/interim/steering_dagger/${item}
        --metrics metrics/steering/dagger/${item}.json
        --config params/resolved/steering/${item}.yaml
      deps:
        - pipelines/dagger_steering.py
        - src/pernn/steering/dagger_stage.py
        - src/pernn/steering/dagger.py
        - src/pernn/steering/stages.py
        - src/pernn/steering/train.py
        - src/pernn/steering/data.py
        - src/pernn/steering/features.py
        - src/pernn/steering/clean.py
        - src/pernn/steering/policy.py
        - src/pernn/steering/live.py
        - src/pernn/steering/control.py
        - src/pernn/steering/config.py
        - src/pernn/torcs/episode.py
        - src/pernn/torcs/bridge.py
        - src/pernn/nn
        - src/pernn/train
        - torcs/robot
        - data/processed/steering/train.parquet
        - data/processed/steering/val.parquet
        - metrics/steering/data/split.json
        - params/resolved/steering/${item}.yaml
      params:                     # every key but `models` (the matrix: adding a model adds a stage)
        - dagger_steering.rounds
        - dagger_steering.beta
        - dagger_steering.episodes
        - dagger_steering.max_distance_m
        - dagger_steering.max_ticks_per_round
        - dagger_steering.stride
        - dagger_steering.demonstrations
        - dagger_steering.final_drive
        - dagger_steering.takeover
        - dagger_steering.validation
        - dagger_steering.select
        - dagger_steering.seed
        - train_steering.use_tuned
        - evaluate_steering
        - steering_metrics
        - clean_torcs
        - torcs.sensors
        - torcs.termination
        - torcs.expert
        - torcs.grid
      outs:
        - models/steering_dagger/${item}
        - data/interim/steering_dagger/${item}
      metrics:
        - metrics/steering/dagger/${item}.json:
            cache: false

  evaluate_steering_dagger:       # the DAgger policies through the same live evaluation
    foreach: ${dagger_steering.models}
    do:
      cmd: >-
        ${python} pipelines/evaluate_steering.py --model ${item}
        --split metrics/steering/data/split.json --models models/steering_dagger/${item}
        --data data/processed/steering --train-metrics metrics/steering/dagger/${item}.json
        --out results/steering_dagger/${item} --metrics metrics/steering/eval_dagger/${item}.json
      deps:
        - pipelines/evaluate_steering.py
        - src/pernn/steering/stages.py   # run_evaluate
        - src/pernn/steering/live.py
        - src/pernn/steering/evaluate.py
        - src/pernn/steering/control.py
        - src/pernn/steering/policy.py
        - src/pernn/steering/metrics.py
        - src/pernn/torcs/episode.py
        - src/pernn/torcs/bridge.py
        - torcs/robot
        - models/steering_dagger/${item}
        - metrics/steering/dagger/${item}.json
        - data/processed/steering/test.parquet
        - metrics/steering/data/split.json
      params:
        - evaluate_steering
        - steering_metrics
        - steering_physics
        - torcs.car
        - torcs.sensors
        - torcs.termination
        - torcs.expert
        - torcs.grid
      outs:
        - results/steering_dagger/${item}
      metrics:
        - metrics/steering/eval_dagger/${item}.json:
            cache: false

  report_steering:
    cmd: >-
      ${python} pipelines/report_steering.py --metrics metrics/steering --results results/steering
      --models models/steering --split metrics/steering/data/split.json --out reports/steering.md
      --figures reports/steering --summary reports/steering_summary.json
    deps:
      - pipelines/report_steering.py
      - src/pernn/steering/report.py
      - src/pernn/steering/paper.py
      - src/pernn/report.py
      - src/pernn/steering/metrics.py
      - metrics/steering/train
      - metrics/steering/eval
      - metrics/steering/dagger
      - metrics/steering/eval_dagger
      - results/steering
      - results/steering_dagger
      - models/steering
      - metrics/steering/data/split.json
    params:
      - report_steering
      - train_steering.models
      - train_steering.stride
      - train_steering.phase2_data
      - train_steering.seeds
      - dagger_steering
      - evaluate_steering
      - steering_metrics.offtrack_trackpos
    outs:
      - reports/steering.md:
          cache: false
      - reports/steering:
          cache: false
    metrics:
      - reports/steering_summary.json:
          cache: false

  # --- NEE case study (docs/nee.md): gaps, models x seeds, evaluation, report -------------------
  gaps_nee:
    cmd: ${python} pipelines/gaps_nee.py data/processed/nee/gaps.parquet
    deps:
      - pipelines/gaps_nee.py
      - src/pernn/nee/gaps.py
      - src/pernn/nee/config.py
      - src/pernn/nee/stages.py
      - data/processed/flux/${nee_data.site}/model_table.parquet
    params:
      - nee_data.site
      - nee_gaps
    outs:
      - data/processed/nee/gaps.parquet


  configure_nee:                  # each model's resolved configuration (what its stages run with)
    cmd: ${python} pipelines/configure.py nee params/resolved/nee
    deps:
      - pipelines/configure.py
      - src/pernn/nee/config.py
      - src/pernn/train/runs.py
    params:
      - nee_data.features
      - nee_data.feature_sets
      - nee_models
      - physics
      - train_nee
    outs:
      - params/resolved/nee:
          cache: false            # small, readable, versioned in git

  tune_nee:                       # one Optuna study per model (docs/tuning.md); budget 0 = no-op
    foreach: ${train_nee.models}
    do:
      cmd: >-
        ${python} pipelines/tune_nee.py --model ${item} --out params/tuned_nee/${item}.yaml
        --metrics metrics/nee/tune/${item}.json
      deps:
        - pipelines/tune_nee.py
        - src/pernn/tune
        - src/pernn/nee/config.py   # the modules training runs (not gaps, scoring, report:
        - src/pernn/nee/data.py     # editing the evaluation does not retrain or retune)
        - src/pernn/nee/train.py
        - src/pernn/nee/stages.py
        - src/pernn/nn
        - src/pernn/train
        - src/pernn/baselines/trees.py
        - data/processed/flux/${nee_data.site}/train.parquet
        - data/processed/flux/${nee_data.site}/val.parquet
        - params/resolved/nee/${item}.yaml   # the model's entry, phases, train keys, seeds
      params:                     # not `tune:` (storage, workers): how, not what
        - tune_nee
      outs:
        - params/tuned_nee/${item}.yaml:
            cache: false          # small, readable, versioned in git
      metrics:
        - metrics/nee/tune/${item}.json:
            cache: false

  train_nee:                      # one stage per model; its seeds train inside it
    foreach: ${train_nee.models}
    do:
      cmd: >-
        ${python} pipelines/train_nee.py --model ${item} --out models/nee/${item}
        --metrics metrics/nee/train/${item}.json --tuned params/tuned_nee/${item}.yaml
        --config params/resolved/nee/${item}.yaml
      deps:
        - pipelines/train_nee.py
        - src/pernn/nee/config.py   # the modules training runs (see tune_nee)
        - src/pernn/nee/data.py
        - src/pernn/nee/train.py
        - src/pernn/nee/stages.py
        - src/pernn/nn
        - src/pernn/train
        - src/pernn/overrides.py
        - src/pernn/baselines/trees.py
        - data/processed/flux/${nee_data.site}/train.parquet
        - data/processed/flux/${nee_data.site}/val.parquet
        - params/tuned_nee/${item}.yaml
        - params/resolved/nee/${item}.yaml   # the model's entry, phases, train keys, seeds
      params:
        - train_nee.use_tuned
      outs:
        - models/nee/${item}
      metrics:
        - metrics/nee/train/${item}.json:
            cache: false

  evaluate_nee:
    foreach: ${train_nee.models}
    do:
      cmd: >-
        ${python} pipelines/evaluate_nee.py --model ${item} --models models/nee/${item}
        --train-metrics metrics/nee/train/${item}.json --gaps data/processed/nee/gaps.parquet
        --out results/nee/${item} --metrics metrics/nee/eval/${item}.json
      deps:
        - pipelines/evaluate_nee.py
        - src/pernn/nee/config.py   # the modules evaluation runs (not scoring or the report)
        - src/pernn/nee/data.py
        - src/pernn/nee/evaluate.py
        - src/pernn/nee/gaps.py
        - src/pernn/nee/predictors.py
        - src/pernn/nee/stages.py
        - src/pernn/nn
        - src/pernn/baselines/trees.py
        - src/pernn/metrics.py
        - src/pernn/baselines/mds.py
        - models/nee/${item}
        - metrics/nee/train/${item}.json
        - data/processed/flux/${nee_data.site}/model_table.parquet
        - data/processed/flux/${nee_data.site}/train.parquet   # training means (the anchor start)
        - data/processed/flux/${nee_data.site}/val.parquet
        - data/processed/flux/${nee_data.site}/test.parquet
        - data/processed/nee/gaps.parquet
        - params/resolved/nee/${item}.yaml   # the model's entry, phases, train keys, seeds
      params:
        - evaluate_nee
      outs:
        - results/nee/${item}
      metrics:
        - metrics/nee/eval/${item}.json:
            cache: false

  evaluate_nee_reference:
    cmd: >-
      ${python} pipelines/evaluate_nee_reference.py --gaps data/processed/nee/gaps.parquet
      --out results/nee/reference --metrics metrics/nee/reference.json
    deps:
      - pipelines/evaluate_nee_reference.py
      - src/pernn/nee/config.py     # the modules the reference fillers run
      - src/pernn/nee/data.py
      - src/pernn/nee/evaluate.py
      - src/pernn/nee/gaps.py
      - src/pernn/nee/stages.py
      - src/pernn/flux/lloyd_taylor.py
      - src/pernn/baselines/mds.py
      - src/pernn/metrics.py
      - data/processed/flux/${nee_data.site}/model_table.parquet
      - data/processed/flux/${nee_data.site}/train.parquet   # the training mean rb
      - data/processed/flux/${nee_data.site}/val.parquet
      - data/processed/flux/${nee_data.site}/test.parquet
      - data/processed/nee/gaps.parquet
    params:
      - nee_data
      - evaluate_nee
    outs:
      - results/nee/reference
    metrics:
      - metrics/nee/reference.json:
          cache: false

  train_nee_record:               # gap-fillers on the whole record outside each fold's gaps
    foreach: ${nee_record.models}
    do:
      cmd: >-
        ${python} pipelines/train_nee_record.py --model ${item}
        --gaps data/processed/nee/gaps.parquet --out models/nee_record/${item}
        --metrics metrics/nee/record/train/${item}.json --tuned params/tuned_nee/${item}.yaml
        --config params/resolved/nee/${item}.yaml
      deps:
        - pipelines/train_nee_record.py
        - src/pernn/nee/record.py
        - src/pernn/nee/config.py   # the modules training runs (see tune_nee)
        - src/pernn/nee/data.py
        - src/pernn/nee/train.py
        - src/pernn/nee/stages.py
        - src/pernn/nn
        - src/pernn/train
        - src/pernn/overrides.py
        - src/pernn/baselines/trees.py
        - data/processed/flux/${nee_data.site}/train.parquet
        - data/processed/flux/${nee_data.site}/val.parquet
        - data/processed/flux/${nee_data.site}/test.parquet
        - data/processed/nee/gaps.parquet
        - params/tuned_nee/${item}.yaml
        - params/resolved/nee/${item}.yaml
      params:                     # not nee_record.models: adding a model adds its stages
        - train_nee.use_tuned
        - nee_record.folds
        - nee_record.seeds
        - nee_record.holdout_fraction
        - nee_record.holdout_seed
        - nee_record.label_margin_days
      outs:
        - models/nee_record/${item}
      metrics:
        - metrics/nee/record/train/${item}.json:
            cache: false

  evaluate_nee_record:            # each gap filled by its fold's whole-record model
    foreach: ${nee_record.models}
    do:
      cmd: >-
        ${python} pipelines/evaluate_nee_record.py --model ${item}
        --models models/nee_record/${item} --train-metrics metrics/nee/record/train/${item}.json
        --gaps data/processed/nee/gaps.parquet --out results/nee_record/${item}
        --metrics metrics/nee/record/eval/${item}.json
      deps:
        - pipelines/evaluate_nee_record.py
        - src/pernn/nee/record.py
        - src/pernn/nee/config.py
        - src/pernn/nee/data.py
        - src/pernn/nee/evaluate.py
        - src/pernn/nee/gaps.py
        - src/pernn/nee/predictors.py
        - src/pernn/nee/stages.py
        - src/pernn/nn
        - src/pernn/baselines/trees.py
        - models/nee_record/${item}
        - metrics/nee/record/train/${item}.json
        - data/processed/flux/${nee_data.site}/model_table.parquet
        - data/processed/nee/gaps.parquet
      params:
        - evaluate_nee
        - nee_record.folds
        - nee_record.seeds
      outs:
        - results/nee_record/${item}
      metrics:
        - metrics/nee/record/eval/${item}.json:
            cache: false

  score_nee:                      # every filler on the same points; variants chosen on val gaps
    cmd: >-
      ${python} pipelines/score_nee.py --results results/nee --train-metrics metrics/nee/train
      --scores results/nee_scores/scores.csv --metrics metrics/nee/gaps.json
      --record-results results/nee_record
    deps:
      - pipelines/score_nee.py
      - src/pernn/nee/scoring_stages.py
      - src/pernn/nee/scoring.py
      - src/pernn/nee/stages.py     # the tracker and the data version
      - src/pernn/nee/record.py     # the whole-record fillers' names
      - src/pernn/metrics.py
      - results/nee
      - results/nee_record
      - metrics/nee/train
    params:
      - evaluate_nee.fallback
      - evaluate_nee.hidden_in_gaps   # with the models' drivers: who cannot fill a real gap
      - nee_data.features
      - nee_data.feature_sets
      - nee_models
      - train_nee.models
      - nee_record.models
    outs:
      - results/nee_scores/scores.csv
    metrics:
      - metrics/nee/gaps.json:    # every filler x split x view x length (~0.5 MB): in the DVC
          cache: true             # cache, not git; `dvc metrics show` still reads it

  fullday_nee:                    # every half hour of the test gaps: MDS, the daytime physics, networks
    cmd: >-
      ${python} pipelines/fullday_nee.py --clean data/interim/flux/${nee_data.site}/clean.parquet
      --gaps data/processed/nee/gaps.parquet --models models/nee_fullday
      --scores results/nee_fullday/scores.csv --metrics metrics/nee/fullday.json
      --report reports/fullday.md
    deps:
      - pipelines/fullday_nee.py
      - src/pernn/nee/fullday.py
      - src/pernn/nee/fullday_model.py
      - src/pernn/nee/fullday_gap.py
      - src/pernn/nee/fullday_trees.py
      - src/pernn/baselines/trees.py
      - src/pernn/nee/gaps.py
      - src/pernn/nee/stages.py
      - src/pernn/flux/daytime.py
      - src/pernn/flux/solar.py
      - src/pernn/flux/lloyd_taylor.py
      - src/pernn/flux/features.py
      - src/pernn/flux/split.py
      - src/pernn/baselines/mds.py
      - src/pernn/nn
      - src/pernn/train
      - data/interim/flux/${nee_data.site}/clean.parquet
      - data/processed/nee/gaps.parquet
    params:
      - nee_data.site
      - nee_fullday
      - nee_gaps                  # the gap-conditioned networks' simulated gaps
      - partition_day_flux
      - physics.lasslop
      - flux_sites.${nee_data.site}.split
    outs:
      - models/nee_fullday
      - results/nee_fullday/scores.csv
      - reports/fullday.md:
          cache: false
    metrics:
      - metrics/nee/fullday.json:
          cache: false

  annual_nee:                     # annual sums of the test years: MDS, daytime partitioning, networks
    cmd: >-
      ${python} pipelines/annual_nee.py --clean data/interim/flux/${nee_data.site}/clean.parquet
      --models models/nee_fullday --out results/nee_fullday/annual.csv
      --metrics metrics/nee/annual.json --report reports/annual.md
    deps:
      - pipelines/annual_nee.py
      - src/pernn/nee/annual.py
      - src/pernn/nee/fullday.py
      - src/pernn/nee/fullday_model.py
      - src/pernn/nee/fullday_gap.py
      - src/pernn/nee/fullday_trees.py
      - src/pernn/baselines/trees.py
      - src/pernn/nee/gapfill.py      # random_sum_sd (REddyProc's aggUncertainty)
      - src/pernn/flux/daytime.py
      - src/pernn/flux/solar.py
      - src/pernn/flux/features.py
      - src/pernn/baselines/mds.py
      - src/pernn/nn
      - data/interim/flux/${nee_data.site}/clean.parquet
      - models/nee_fullday
    params:
      - nee_data.site
      - nee_annual
      - nee_fullday
      - partition_day_flux
      - flux_sites.${nee_data.site}.split
    outs:
      - results/nee_fullday/annual.csv
      - reports/annual.md:
          cache: false
    metrics:
      - metrics/nee/annual.json:
          cache: false

  nee_sites:                      # the gap-filling study on each further site (params nee_sites)
    foreach: ${nee_sites}
    do:
      cmd: >-
        ${python} pipelines/nee_sites.py ${key} results/nee_sites/${key}
        metrics/nee/sites/${key}.json
      deps:
        - pipelines/nee_sites.py
        - src/pernn/nee/sites.py
        - src/pernn/nee/stages.py   # the chain's modules (not the report: editing it reruns
        - src/pernn/nee/config.py   # only report_nee)
        - src/pernn/nee/data.py
        - src/pernn/nee/train.py
        - src/pernn/nee/export.py
        - src/pernn/nee/evaluate.py
        - src/pernn/nee/gaps.py
        - src/pernn/nee/predictors.py
        - src/pernn/nee/record.py
        - src/pernn/nee/scoring.py
        - src/pernn/nee/scoring_stages.py
        - src/pernn/nn
        - src/pernn/train
        - src/pernn/overrides.py
        - src/pernn/metrics.py
        - src/pernn/baselines/mds.py
        - src/pernn/baselines/trees.py
        - src/pernn/flux/lloyd_taylor.py   # the physics-alone fillers
        - data/processed/flux/${key}/model_table.parquet
        - data/processed/flux/${key}/train.parquet
        - data/processed/flux/${key}/val.parquet
        - data/processed/flux/${key}/test.parquet
      params:
        - nee_sites.${key}
        - nee_data.processed_dir
        - nee_data.features
        - nee_data.feature_sets
        - nee_models
        - physics
        # train_nee key by key but models, seeds and use_tuned (the main site's: the site sets
        # its own), so that adding a main-site model does not rerun every site, and workers
        # (how many processes train the seeds, not what they compute)
        - train_nee.batch_size
        - train_nee.lr
        - train_nee.weight_decay
        - train_nee.loss_scale
        - train_nee.scheduler
        - train_nee.grad_clip
        - train_nee.threads
        - train_nee.log_model
        - train_nee.schedules
        - nee_gaps
        - evaluate_nee
        - nee_record.folds
        - nee_record.seeds
        - nee_record.holdout_fraction
        - nee_record.holdout_seed
        - nee_record.label_margin_days
      outs:
        - results/nee_sites/${key}
      metrics:
        - metrics/nee/sites/${key}.json:
            cache: false

  report_nee:
    cmd: >-
      ${python} pipelines/report_nee.py --metrics metrics/nee --results results/nee
      --models models/nee --gaps data/processed/nee/gaps.parquet --out reports/nee.md
      --figures reports/nee --summary reports/nee_summary.json --sites results/nee_sites
    deps:
      - pipelines/report_nee.py
      - src/pernn/nee/scoring_stages.py
      - src/pernn/nee/report.py
      - src/pernn/nee/record.py
      - src/pernn/nee/paper.py
      - src/pernn/nee/sites.py
      - src/pernn/nee/stages.py
      - src/pernn/report.py
      - src/pernn/metrics.py
      - metrics/nee/eval
      - metrics/nee/train
      - metrics/nee/reference.json
      - metrics/nee/gaps.json
      - metrics/nee/record/train
      - results/nee
      - models/nee
      - data/processed/nee/gaps.parquet
      - results/nee_sites           # every nee_sites@<site> output
    params:
      - report_nee
      - nee_sites
      - train_nee.models
      - evaluate_nee.calibration_days
    outs:
      - reports/nee.md:
          cache: false
      - reports/nee:
          cache: false
    metrics:
      - reports/nee_summary.json:
          cache: false

# `dvc plots show` (writes dvc_plots/index.html) and `dvc plots diff`: learning curves from the
# training histories, gap-fill traces from the report, and the report's PNG figures.
plots:
  - nee_learning_curves:
      title: NEE, validation MAE of NEE_t+1 per epoch (seed 0, both phases)
      template: linear
      x: global_epoch
      x_label: epoch
      y_label: validation MAE (µmol m-2 s-1)
      y:
        models/nee/pernn/seed_0/history.csv: val/nee_next_mae
        models/nee/pernn_noskip/seed_0/history.csv: val/nee_next_mae
        models/nee/penn/seed_0/history.csv: val/nee_next_mae
        models/nee/penn_noskip/seed_0/history.csv: val/nee_next_mae
        models/nee/pinn/seed_0/history.csv: val/nee_next_mae
        models/nee/fcnn/seed_0/history.csv: val/nee_next_mae
  - nee_train_loss:
      title: NEE, training loss per epoch (seed 0)
      template: linear
      x: global_epoch
      x_label: epoch
      y_label: train loss (scaled)
      y:
        models/nee/pernn/seed_0/history.csv: train/loss
        models/nee/penn/seed_0/history.csv: train/loss
        models/nee/pinn/seed_0/history.csv: train/loss
        models/nee/fcnn/seed_0/history.csv: train/loss
  - nee_gap_1d:
      title: NEE gap-filling, a one-day gap (no NEE seen inside)
      template: linear
      x: hours
      x_label: hours since the first scored half-hour
      y_label: NEE (µmol m-2 s-1)
      y:
        reports/nee/trace_1d.csv: [observed, PERNN-met, "PERNN-met (Reco, calibrated)", MDS, "Physics alone (Lloyd-Taylor)", Persistence]
  - nee_gap_1w:
      title: NEE gap-filling, a one-week gap
      template: linear
      x: hours
      x_label: hours since the first scored half-hour
      y_label: NEE (µmol m-2 s-1)
      y:
        reports/nee/trace_1w.csv: [observed, PERNN-met, "PERNN-met (Reco, calibrated)", MDS, "Physics alone (Lloyd-Taylor)", Persistence]
  - nee_gap_1m:
      title: NEE gap-filling, a one-month gap
      template: linear
      x: hours
      x_label: hours since the first scored half-hour
      y_label: NEE (µmol m-2 s-1)
      y:
        reports/nee/trace_1m.csv: [observed, PERNN-met, "PERNN-met (Reco, calibrated)", MDS, "Physics alone (Lloyd-Taylor)", Persistence]
  - nee_gap_1q:
      title: NEE gap-filling, a one-quarter gap
      template: linear
      x: hours
      x_label: hours since the first scored half-hour
      y_label: NEE (µmol m-2 s-1)
      y:
        reports/nee/trace_1q.csv: [observed, PERNN-met, "PERNN-met (Reco, calibrated)", MDS, "Physics alone (Lloyd-Taylor)", Persistence]
  - reports/nee/learning_curves.png
  - reports/nee/physics_vs_observed.png
  - reports/nee/gap_1w.png
