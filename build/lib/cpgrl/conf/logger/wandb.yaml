# torchrl's WandbLogger, offline by default (no network needed; pip install wandb):
#   wandb sync <run>/logs/wandb/offline-run-*       to upload later
#   logger.wandb_mode=online logger.project=<yours> to log live
backend: wandb
