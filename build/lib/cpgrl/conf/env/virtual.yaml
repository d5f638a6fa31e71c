# The virtual system (cpgrl.envs.virtual.VirtualEnvConfig): 1 ms physics, u held 30 ms.
physics:
  dt: 0.001
n_substeps: 30
episode_s: 5.0
fall_height: 0.7
init_noise: 0.0
