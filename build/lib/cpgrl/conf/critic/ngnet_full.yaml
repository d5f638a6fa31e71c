# The paper's critic input size z = (nu, x without hip x, u): 24 + 11 + 6 = 41 dims; u enters
# as its exploration part u - pi(S) (see cpgrl.ngnet.critic.CriticConfig).
features: [cpg_u, cpg_v, hip_z, hip_vel, theta, dtheta, action_delta_flexor]
