# torchrl's TensorboardLogger: event files under <run>/logs (pip install tensorboard)
#   tensorboard --logdir outputs/train
backend: tensorboard
