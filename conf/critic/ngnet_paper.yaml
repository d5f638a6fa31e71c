# The paper's critic input as written (Sato, Nakamura & Ishii 2002; docs/spec/cpg_actor_critic.md
# section 2): z = (nu, x, u) with nu the CPG's (u, v) of its 12 neurons (24), x the body
# without the hip's x (hip z, its velocity, the four angles and their rates: 11) and u the
# actor's output itself, its six independent flexor entries (the extensors mirror them): 41.
features: [cpg_u, cpg_v, hip_z, hip_vel, theta, dtheta, action_flexor]
