"""Tools that run the nodes as processes: ``smc run``, ``smc demo`` (run_cmd), ``smc param`` (param_cmd)."""
