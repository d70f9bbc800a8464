"""Baselines the SPFFD is measured against: diffeomorphic FFD, Mesh-Match-and-Repair, and peers."""
