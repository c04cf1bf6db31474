"""fmgrasp_env."""
