# Shadows the real mujoco for the bridge test of a missing environment dependency.
raise ModuleNotFoundError("No module named 'mujoco' (shadowed by the envs bridge test)", name="mujoco")
