"""The autonomous side of shared control: the thrust map U / U^-1 and the MPC (paper II.E)."""
