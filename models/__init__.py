"""Package-data anchor: the MJCF models and object assets (see ``fmgrasp_env.paths``)."""
