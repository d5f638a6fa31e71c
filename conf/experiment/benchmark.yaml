# @package _global_
# The robust-walk benchmark's runs of the learner (docs/protocol.md): the native backend, the
# whole budget (the protocol's last mark ends the run; algo.episodes only caps it), the result
# recorded at every budget mark; one seed per command, resumable (resume=auto):
#   for s in $(seq 0 19); do python experiments/train.py experiment=benchmark seed=$s \
#     resume=auto hydra.run.dir=multirun/benchmark/cpg_actor_critic/seed$s; done
# then experiments/benchmark.py over the folder.
env:
  backend: native
algo:
  episodes: 100000
  stop_when_settled: false
video:
  enabled: false
# as a multirun (one process, seeds in turn): python experiments/train.py -m experiment=benchmark
# two jobs side by side (joblib cannot resolve the folder's ${hydra:runtime.choices.algo}: name it):
#   python experiments/train.py -m experiment=benchmark hydra/launcher=joblib hydra.launcher.n_jobs=2 \
#     hydra.sweep.dir=multirun/benchmark/cpg_actor_critic
hydra:
  sweeper:
    params:
      seed: range(0,20)
  sweep:
    dir: multirun/benchmark/${hydra:runtime.choices.algo}
    subdir: seed${seed}
