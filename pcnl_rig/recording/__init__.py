"""pcnl_rig.recording."""
