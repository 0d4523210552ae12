# The paper's full protocol: dotted params.yaml keys and the values that replace them in a DVC
# experiment (`make repro-paper` = `dvc exp run` with one `-S key=value` per line below; the
# experiment's params.yaml then holds these values, so it says what ran). Every key must exist
# in params.yaml (`pernn config profile paper` checks and prints the -S arguments).
train_nee.seeds: [0, 1, 2, 3, 4]
nee_record.models: [pernn_met, pinn_met, xgb_drivers_met]
nee_record.folds: 5
nee_record.seeds: [0, 1, 2]
tune_nee.n_trials: 50
tune_steering.n_trials: 30
train_steering.seeds: [0, 1, 2, 3, 4]
train_steering.stride: 2
train_steering.max_epochs: null
evaluate_steering.test_stride: 1
dagger_steering.models: [fcnn_small, fcnn_medium, fcnn_large, pinn, penn, pernn]
dagger_steering.max_ticks_per_round: 120000
dagger_steering.stride: 2
