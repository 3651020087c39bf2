"""Helpers shared by the tests: synthetic recorded data (data_synth) and test controllers (sim_support)."""
