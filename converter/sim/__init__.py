"""Simulation of exported models: scenario files, forward runs, rendering."""
