"""pcnl_rig.sim_doubles."""
