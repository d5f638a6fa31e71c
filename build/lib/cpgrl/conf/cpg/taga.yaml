# Taga's (1991) oscillator network (cpgrl.cpg.network.CPGConfig).
u0: 5.5
beta: 2.5
integrator: euler
