"""smc_plant_sim."""

from smc_plant_sim import kernel_cache as _kernel_cache

_kernel_cache.apply()
