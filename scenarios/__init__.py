"""Example scenario files, shipped inside the package as allscan_sim.scenarios."""
