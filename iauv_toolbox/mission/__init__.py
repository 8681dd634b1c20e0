"""Mission: the docking state machine (§6, Fig. 3)."""
