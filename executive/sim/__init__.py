"""executive/sim."""
