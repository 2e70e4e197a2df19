"""smc_control."""
