# A reduced critic input: body state and contacts plus the exploration part of u (19 dims):
# hip_z, hip_vel, theta, dtheta, contact, action_delta_flexor. It is CriticConfig's default
# (cpgrl.algos.critics; one place: edit it there).
