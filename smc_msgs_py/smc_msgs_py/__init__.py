"""smc_msgs_py."""
