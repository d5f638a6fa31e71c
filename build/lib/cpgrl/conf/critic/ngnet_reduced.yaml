# A reduced critic input: body state and contacts plus the exploration part of u (19 dims).
features: [hip_z, hip_vel, theta, dtheta, contact, action_delta_flexor]
