# @package _global_
# The robust-walk benchmark's runs of CMA-ES (docs/protocol.md): the learner's budget, world and
# result rule (cpgrl.protocol.ResultTracker); a seed whose folder has no summary.json is run
# again from the start (CMA-ES keeps no mid-run checkpoint):
#   for s in $(seq 0 19); do d=multirun/benchmark/cmaes/seed$s; [ -f $d/summary.json ] || \
#     { rm -rf $d; python experiments/train_cmaes.py experiment=benchmark_cmaes seed=$s hydra.run.dir=$d; }; done
env:
  backend: native
cmaes:
  stop_when_settled: false
video:
  enabled: false
# as a multirun (one process, seeds in turn): python experiments/train_cmaes.py -m experiment=benchmark_cmaes
hydra:
  sweeper:
    params:
      seed: range(0,20)
  sweep:
    dir: multirun/benchmark/cmaes
    subdir: seed${seed}
