"""pcnl_rig.analysis."""
