"""pcnl_rig.drivers.ur."""
