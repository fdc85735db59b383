"""pcnl_rig.drivers.ft300."""
