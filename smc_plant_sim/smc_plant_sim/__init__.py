"""smc_plant_sim."""
