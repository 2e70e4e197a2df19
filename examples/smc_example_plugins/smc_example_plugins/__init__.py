"""An example plugin package for smc-actuators: the plant ``dc_motor`` and the law ``terminal_smc``."""
