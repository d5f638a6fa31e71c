# The virtual system (cpgrl.envs.virtual.VirtualEnvConfig): 1 ms physics, u held 30 ms, 5 s
# episodes. Every value is the dataclass's default (one place: edit it there); override any
# on the command line, e.g. env.backend=native env.episode_s=10.
