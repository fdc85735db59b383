"""pcnl_rig.drivers."""
