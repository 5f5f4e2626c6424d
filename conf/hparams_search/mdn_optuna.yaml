# @package _global_
# tdcr-train -m hparams_search=mdn_optuna : an Optuna (TPE) search over the MDN's width,
# depth, learning rate, weight decay and batch size at a fixed K (model.n_components, 5
# unless given), minimising the validation NLL. One MLflow parent, one child per trial;
# jobs are named by their parameters (k05-width=64-depth=3-lr=...), so a trial that repeats
# a finished one is skipped. The study lives in ${paths.root_dir}/optuna.db under the sweep's
# name: running the same command again continues it (n_trials more trials).
#   tdcr-train -m hparams_search=mdn_optuna model.n_components=3 hydra.sweeper.n_trials=40
defaults:
  - override /hydra/sweeper: optuna

sweep_name: mdn_optuna
# the job result the app returns to the sweeper (minimised)
optimized_metric: best/val/nll

hydra:
  mode: MULTIRUN
  sweeper:
    storage:
      _target_: tdcr_mdn.cli.optuna_storage.rdb_storage
      url: sqlite:///${paths.root_dir}/optuna.db
    study_name: ${sweep_name}
    direction: minimize
    n_trials: 20
    # trials launched at once (the launcher runs them side by side: hydra/launcher=joblib)
    n_jobs: 1
    sampler:
      _target_: optuna.samplers.TPESampler
      # fixed: a re-run of an interrupted search draws the same start-up trials, whose
      # finished jobs are skipped and whose unfinished job resumes from its checkpoint
      seed: 1234
      n_startup_trials: 10
    params:
      model.width: choice(32, 64, 128, 256)
      model.depth: choice(2, 3, 4)
      model.optimizer.lr: tag(log, interval(0.0003, 0.01))
      model.optimizer.weight_decay: choice(0.0, 1.0e-5, 1.0e-4, 1.0e-3)
      datamodule.batch_size: choice(16, 32, 64)
