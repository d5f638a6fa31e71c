# Taga's (1991) oscillator network (cpgrl.cpg.network.CPGConfig): u0 5.5, beta 2.5, the Euler
# integrator. Every value is the dataclass's default (one place: edit it there).
