"""MJCF models of the cell, shipped inside the package as allscan_sim.models."""
