# Shadows the real gymnasium for the bridge test of a missing gymnasium.
raise ModuleNotFoundError("No module named 'gymnasium' (shadowed by the envs bridge test)", name="gymnasium")
