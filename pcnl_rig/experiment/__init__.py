"""pcnl_rig.experiment."""
