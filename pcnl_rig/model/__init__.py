"""pcnl_rig.model."""
