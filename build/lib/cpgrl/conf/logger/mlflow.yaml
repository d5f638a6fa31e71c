# torchrl's MLFlowLogger, a file store under <run>/logs (pip install mlflow)
backend: mlflow
